//! One `encode` and one `decode` for every [`Message`], in either wire format.
//!
//! Postcard (the default) is `varint(version) ‖ postcard(message)`, the stable, documented
//! postcard wire format. JSON is the message's fields as one object plus a `"version"` key, for
//! tools in other languages. The Zenoh encoding of a sample says which format it carries; see
//! [`WireFormat::encoding`] and [`WireFormat::from_encoding`].
//!
//! Decoding bounds the payload size ([`MAX_PAYLOAD_BYTES`]), rejects trailing bytes, refuses
//! other versions, applies the message's range checks, and never panics: every failure is a
//! [`DecodeError`] that names the message and, where it can, the field.

use crate::messages::Message;
use crate::validate::InvalidField;

/// Largest payload a decoder accepts, in bytes. The biggest message, a full [`crate::Plan`],
/// is far below this in either format.
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;

/// Zenoh encoding string of postcard payloads. Not in Zenoh's built-in table, so it travels as
/// a custom encoding string.
pub const POSTCARD_ENCODING: &str = "application/postcard";
/// Zenoh encoding string of JSON payloads (Zenoh's built-in `application/json`).
pub const JSON_ENCODING: &str = "application/json";

/// A wire format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WireFormat {
    #[default]
    Postcard,
    Json,
}

impl WireFormat {
    /// The Zenoh encoding string to put on samples of this format.
    pub const fn encoding(self) -> &'static str {
        match self {
            WireFormat::Postcard => POSTCARD_ENCODING,
            WireFormat::Json => JSON_ENCODING,
        }
    }

    /// The format of a received sample from its Zenoh encoding string. A schema suffix
    /// (`application/json;ultraspot.spot`) is ignored.
    pub fn from_encoding(encoding: &str) -> Option<WireFormat> {
        match encoding.split(';').next().unwrap_or_default().trim() {
            POSTCARD_ENCODING => Some(WireFormat::Postcard),
            JSON_ENCODING | "text/json" => Some(WireFormat::Json),
            _ => None,
        }
    }
}

impl std::str::FromStr for WireFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "postcard" => Ok(WireFormat::Postcard),
            "json" => Ok(WireFormat::Json),
            other => Err(format!("unknown wire format {other:?}: use \"postcard\" or \"json\"")),
        }
    }
}

/// Why a payload was not decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{kind}: payload of {len} bytes exceeds the {MAX_PAYLOAD_BYTES}-byte limit")]
    TooLarge { kind: &'static str, len: usize },
    #[error("{kind}: payload is empty")]
    Empty { kind: &'static str },
    #[error("{kind}: wire version {found} is not supported (this build speaks version {expected})")]
    Version { kind: &'static str, found: u64, expected: u16 },
    #[error("{kind}: malformed at field `{field}`: {detail}")]
    Malformed { kind: &'static str, field: String, detail: String },
    #[error("{kind}: {extra} unexpected bytes after the message")]
    TrailingBytes { kind: &'static str, extra: usize },
    #[error("{kind}: {source}")]
    Invalid {
        kind: &'static str,
        #[source]
        source: InvalidField,
    },
}

impl DecodeError {
    /// The field the error is about, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            DecodeError::Malformed { field, .. } => Some(field),
            DecodeError::Invalid { source, .. } => Some(&source.field),
            _ => None,
        }
    }
}

/// Why a message could not be encoded (only an out-of-range value, which would be rejected by
/// every decoder, or a bug).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    #[error("{kind}: refusing to send an invalid message: {source}")]
    Invalid {
        kind: &'static str,
        #[source]
        source: InvalidField,
    },
    #[error("{kind}: {detail}")]
    Serialize { kind: &'static str, detail: String },
}

/// Encodes `msg` in `format`, after the same range checks a decoder applies.
pub fn encode<M: Message>(msg: &M, format: WireFormat) -> Result<Vec<u8>, EncodeError> {
    msg.validate().map_err(|source| EncodeError::Invalid { kind: M::KIND, source })?;
    let ser_err = |detail: String| EncodeError::Serialize { kind: M::KIND, detail };
    match format {
        WireFormat::Postcard => postcard::to_stdvec(&(M::VERSION, msg)).map_err(|e| ser_err(e.to_string())),
        WireFormat::Json => {
            let mut value = serde_json::to_value(msg).map_err(|e| ser_err(e.to_string()))?;
            let serde_json::Value::Object(map) = &mut value else {
                return Err(ser_err("JSON form is not an object".into()));
            };
            map.insert("version".into(), M::VERSION.into());
            serde_json::to_vec(&value).map_err(|e| ser_err(e.to_string()))
        }
    }
}

/// Decodes a `M` from `bytes` in `format`. Never panics.
pub fn decode<M: Message>(bytes: &[u8], format: WireFormat) -> Result<M, DecodeError> {
    let kind = M::KIND;
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::TooLarge { kind, len: bytes.len() });
    }
    if bytes.is_empty() {
        return Err(DecodeError::Empty { kind });
    }
    let msg: M = match format {
        WireFormat::Postcard => decode_postcard(bytes)?,
        WireFormat::Json => decode_json(bytes)?,
    };
    msg.validate().map_err(|source| DecodeError::Invalid { kind, source })?;
    Ok(msg)
}

/// Decodes a message of either format, choosing by the Zenoh encoding string; an unknown or
/// missing encoding is tried as postcard, then as JSON.
pub fn decode_with_encoding<M: Message>(bytes: &[u8], encoding: &str) -> Result<M, DecodeError> {
    match WireFormat::from_encoding(encoding) {
        Some(format) => decode(bytes, format),
        None => {
            decode(bytes, WireFormat::Postcard).or_else(|e| decode(bytes, WireFormat::Json).map_err(|_| e))
        }
    }
}

fn path_or_root(path: &serde_path_to_error::Path) -> String {
    let p = path.to_string();
    if p == "." || p.is_empty() { "(message)".into() } else { p }
}

fn decode_postcard<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let kind = M::KIND;
    let (version, body) = postcard::take_from_bytes::<u64>(bytes).map_err(|e| DecodeError::Malformed {
        kind,
        field: "version".into(),
        detail: e.to_string(),
    })?;
    if version != u64::from(M::VERSION) {
        return Err(DecodeError::Version { kind, found: version, expected: M::VERSION });
    }
    let mut de = postcard::Deserializer::from_bytes(body);
    let msg: M = serde_path_to_error::deserialize(&mut de).map_err(|e| DecodeError::Malformed {
        kind,
        field: path_or_root(e.path()),
        detail: postcard_detail(e.inner()),
    })?;
    let rest = de.finalize().map_err(|e| DecodeError::Malformed {
        kind,
        field: "(message)".into(),
        detail: e.to_string(),
    })?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes { kind, extra: rest.len() });
    }
    Ok(msg)
}

fn postcard_detail(e: &postcard::Error) -> String {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => "payload is truncated".into(),
        other => other.to_string(),
    }
}

fn decode_json<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let kind = M::KIND;
    let malformed =
        |field: &str, detail: String| DecodeError::Malformed { kind, field: field.into(), detail };
    let mut value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| malformed("(message)", e.to_string()))?;
    let serde_json::Value::Object(map) = &mut value else {
        return Err(malformed("(message)", "expected a JSON object".into()));
    };
    let version = match map.remove("version") {
        Some(v) => {
            v.as_u64().ok_or_else(|| malformed("version", format!("expected an integer, found {v}")))?
        }
        None => return Err(malformed("version", "missing field `version`".into())),
    };
    if version != u64::from(M::VERSION) {
        return Err(DecodeError::Version { kind, found: version, expected: M::VERSION });
    }
    serde_path_to_error::deserialize(value)
        .map_err(|e| malformed(&path_or_root(e.path()), e.inner().to_string()))
}
