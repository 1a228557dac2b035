//! Identifiers that appear inside key expressions.
//!
//! Every id becomes one chunk of a Zenoh key (`swarm/<uav>/spot/<spot>`), so an id that
//! contained `/` would silently create a different topic and `*` or `$` would turn a publication
//! into a wildcard. Ids are therefore validated when they are built and when they are decoded:
//! 1 to [`MAX_ID_LEN`] bytes of ASCII letters, digits, `-`, `_` and `.`.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Longest id accepted, in bytes. Keeps keys short and bounds decoding.
pub const MAX_ID_LEN: usize = 64;

/// Why a string is not a valid id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdError {
    #[error("id is empty")]
    Empty,
    #[error("id is {len} bytes long, the limit is {MAX_ID_LEN}")]
    TooLong { len: usize },
    #[error("id {id:?} contains {ch:?}: ids may only use ASCII letters, digits, '-', '_' and '.'")]
    ForbiddenChar { id: String, ch: char },
}

/// Checks the id rules of this module.
pub fn validate_id(id: &str) -> Result<(), IdError> {
    if id.is_empty() {
        return Err(IdError::Empty);
    }
    if id.len() > MAX_ID_LEN {
        return Err(IdError::TooLong { len: id.len() });
    }
    match id.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))) {
        Some(ch) => Err(IdError::ForbiddenChar { id: id.to_owned(), ch }),
        None => Ok(()),
    }
}

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// Builds the id, rejecting strings that would break a key expression.
            pub fn new(id: impl Into<String>) -> Result<Self, IdError> {
                let id = id.into();
                validate_id(&id)?;
                Ok(Self(id))
            }

            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl TryFrom<String> for $name {
            type Error = IdError;
            fn try_from(id: String) -> Result<Self, IdError> {
                Self::new(id)
            }
        }

        impl std::str::FromStr for $name {
            type Err = IdError;
            fn from_str(id: &str) -> Result<Self, IdError> {
                Self::new(id)
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> String {
                id.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
    };
}

id_type!(
    /// A UAV of the swarm, e.g. `uav-a`.
    UavId
);
id_type!(
    /// An ultra-spot, unique among the spots of one owner UAV.
    SpotId
);
id_type!(
    /// A Wi-Wi radio on a UAV, unique on that UAV (e.g. `fl`, `fr`, `rl`, `rr`, or `0`…`3`).
    DeviceId
);
id_type!(
    /// A trigger schedule, chosen by the visitor and unique among its schedules.
    ScheduleId
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_plain_ids() {
        for id in ["uav-a", "UAV_01", "spot.3", "0", &"x".repeat(MAX_ID_LEN)] {
            assert!(UavId::new(id).is_ok(), "{id}");
        }
    }

    #[test]
    fn rejects_ids_that_would_break_a_key() {
        assert_eq!(UavId::new(""), Err(IdError::Empty));
        for (id, ch) in [("a/b", '/'), ("a*", '*'), ("$a", '$'), ("a b", ' '), ("a?", '?'), ("é", 'é')] {
            assert_eq!(SpotId::new(id), Err(IdError::ForbiddenChar { id: id.into(), ch }), "{id}");
        }
        assert_eq!(DeviceId::new("x".repeat(MAX_ID_LEN + 1)), Err(IdError::TooLong { len: MAX_ID_LEN + 1 }));
    }

    #[test]
    fn decoding_validates() {
        let err = serde_json::from_str::<UavId>("\"a/b\"").unwrap_err();
        assert!(err.to_string().contains("'/'"), "{err}");
        let ok: UavId = serde_json::from_str("\"uav-b\"").unwrap();
        assert_eq!(ok.as_str(), "uav-b");
    }
}
