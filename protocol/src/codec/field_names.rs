//! Field names for the positional paths of postcard errors.
//!
//! Postcard encodes a struct as a tuple, so a decoding error only knows "element 2 of element
//! 4". Users need `centre.up`. serde hands the field names of every struct to
//! `deserialize_struct`, so this module replays the type's `Deserialize` impl against a tracer
//! that walks down the failing path (filling every other field with a placeholder) and records
//! the name at each step.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, DeserializeSeed, EnumAccess, IntoDeserializer, SeqAccess, VariantAccess, Visitor};
use serde_path_to_error::{Path, Segment};

/// The dotted field path for a positional `path` into a `T`, e.g. `entries[3].exit_time`.
/// Falls back to the positional form where the type does not say more.
pub(crate) fn named_path<'de, T: Deserialize<'de>>(path: &Path) -> String {
    let segments: Vec<&Segment> = path.iter().collect();
    let mut names = Vec::new();
    let _ = T::deserialize(Tracer { want: Some(&segments), names: &mut names });
    if names.len() != segments.len() {
        return path.to_string();
    }
    let mut out = String::new();
    for name in names {
        if !out.is_empty() && !name.starts_with('[') {
            out.push('.');
        }
        out.push_str(&name);
    }
    out
}

/// Ends the replay once the path is walked; also the error of placeholder values that cannot
/// be built.
#[derive(Debug)]
struct Stop;

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("trace stopped")
    }
}

impl std::error::Error for Stop {}

impl de::Error for Stop {
    fn custom<M: fmt::Display>(_: M) -> Self {
        Stop
    }
}

/// `want: Some(path)` walks towards the failing field; `None` produces placeholder values.
struct Tracer<'a, 'n> {
    want: Option<&'a [&'a Segment]>,
    names: &'n mut Vec<String>,
}

impl<'a> Tracer<'a, '_> {
    /// The index the path asks for at this level, if the walk is still on.
    fn wanted_index(&self) -> Result<Option<(usize, &'a [&'a Segment])>, Stop> {
        match self.want {
            None => Ok(None),
            Some([]) => Err(Stop),
            Some([Segment::Seq { index }, rest @ ..]) => Ok(Some((*index, rest))),
            Some(_) => Err(Stop),
        }
    }
}

struct Elements<'a, 'n> {
    len: usize,
    pos: usize,
    target: Option<(usize, &'a [&'a Segment])>,
    names: &'n mut Vec<String>,
}

impl<'de> SeqAccess<'de> for Elements<'_, '_> {
    type Error = Stop;
    fn next_element_seed<S: DeserializeSeed<'de>>(&mut self, seed: S) -> Result<Option<S::Value>, Stop> {
        if self.pos == self.len {
            return Ok(None);
        }
        let want = match self.target {
            Some((index, rest)) if index == self.pos => Some(rest),
            _ => None,
        };
        self.pos += 1;
        seed.deserialize(Tracer { want, names: self.names }).map(Some)
    }
}

impl<'de> de::Deserializer<'de> for Tracer<'_, '_> {
    type Error = Stop;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
        Err(Stop)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Stop> {
        let target = self.wanted_index()?;
        if let Some((index, _)) = target {
            self.names.push(fields.get(index).map_or_else(|| format!("[{index}]"), |f| (*f).to_owned()));
        }
        visitor.visit_seq(Elements { len: fields.len(), pos: 0, target, names: self.names })
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        let target = self.wanted_index()?;
        let len = match target {
            Some((index, _)) => {
                self.names.push(format!("[{index}]"));
                index + 1
            }
            None => 0,
        };
        visitor.visit_seq(Elements { len, pos: 0, target, names: self.names })
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, Stop> {
        let target = self.wanted_index()?;
        if let Some((index, _)) = target {
            self.names.push(format!("[{index}]"));
        }
        visitor.visit_seq(Elements { len, pos: 0, target, names: self.names })
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _: &'static str,
        variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Stop> {
        let (index, rest) = match self.want {
            None => (0, None),
            Some([Segment::Enum { variant }, rest @ ..]) => {
                let index = variant
                    .parse::<usize>()
                    .ok()
                    .or_else(|| variants.iter().position(|v| v == variant))
                    .ok_or(Stop)?;
                self.names.push(variants.get(index).ok_or(Stop)?.to_string());
                (index, Some(rest))
            }
            Some(_) => return Err(Stop),
        };
        visitor.visit_enum(Variant { index: index as u32, want: rest, names: self.names })
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        match self.want {
            None => visitor.visit_none(),
            Some(_) => visitor.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        visitor: V,
    ) -> Result<V::Value, Stop> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.wanted_index()?;
        visitor.visit_bool(false)
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.wanted_index()?;
        // A valid id, so that id types accept the placeholder.
        visitor.visit_str("x")
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.deserialize_str(visitor)
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.wanted_index()?;
        visitor.visit_f64(0.0)
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.deserialize_f64(visitor)
    }

    fn deserialize_u64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.wanted_index()?;
        visitor.visit_u64(0)
    }

    fn deserialize_i64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Stop> {
        self.wanted_index()?;
        visitor.visit_i64(0)
    }

    serde::forward_to_deserialize_any! {
        char bytes byte_buf unit unit_struct tuple_struct map identifier ignored_any
    }

    fn deserialize_u8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_u64(v)
    }
    fn deserialize_u16<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_u64(v)
    }
    fn deserialize_u32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_u64(v)
    }
    fn deserialize_i8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_i64(v)
    }
    fn deserialize_i16<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_i64(v)
    }
    fn deserialize_i32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Stop> {
        self.deserialize_i64(v)
    }
}

struct Variant<'a, 'n> {
    index: u32,
    want: Option<&'a [&'a Segment]>,
    names: &'n mut Vec<String>,
}

impl<'de, 'a, 'n> EnumAccess<'de> for Variant<'a, 'n> {
    type Error = Stop;
    type Variant = Self;
    fn variant_seed<S: DeserializeSeed<'de>>(self, seed: S) -> Result<(S::Value, Self), Stop> {
        let value = seed.deserialize(self.index.into_deserializer())?;
        Ok((value, self))
    }
}

impl<'de> VariantAccess<'de> for Variant<'_, '_> {
    type Error = Stop;
    fn unit_variant(self) -> Result<(), Stop> {
        Ok(())
    }
    fn newtype_variant_seed<S: DeserializeSeed<'de>>(self, seed: S) -> Result<S::Value, Stop> {
        seed.deserialize(Tracer { want: self.want, names: self.names })
    }
    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, Stop> {
        de::Deserializer::deserialize_tuple(Tracer { want: self.want, names: self.names }, len, visitor)
    }
    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Stop> {
        de::Deserializer::deserialize_struct(
            Tracer { want: self.want, names: self.names },
            "",
            fields,
            visitor,
        )
    }
}
