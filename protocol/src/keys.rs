//! Every Zenoh key expression of the protocol comes from this module.
//!
//! Layout, under a configurable prefix (default `swarm`, may have several chunks such as
//! `site-3/swarm`):
//!
//! ```text
//! <prefix>/<uav>/pose                 Pose
//! <prefix>/<uav>/wiwi/<device>        WiWiSample
//! <prefix>/<owner>/spot/<spot>        SpotAnnouncement
//! <prefix>/<uav>/estimate/<owner>/<spot>   Estimate
//! <prefix>/<uav>/plan                 Plan
//! <prefix>/<owner>/schedule           queryable: ScheduleRequest → ScheduleReply
//! <prefix>/<uav>/trigger              TriggerEvent
//! <prefix>/<uav>/guidance             Guidance
//! <prefix>/<uav>/alive                liveliness token
//! <prefix>/<uav>/devices              Devices (an addition: where its Wi-Wi antennas sit)
//! <prefix>/@area/<cell>/<owner>/<spot>  SpotAnnouncement again, by area (see crate::area)
//! ```
//!
//! SPEC §4 writes the estimate key as `<uav>/estimate/<spot>`; spot ids are only unique per
//! owner, so the owner is a chunk of its own. The `@area` keys are an addition to SPEC §4: they
//! let an agent hear only the spots near its route ([`crate::area`]). Ids are validated by their types (see
//! [`crate::ids`]), so no builder here can produce a wildcard by accident.

use crate::area::Cell;
use crate::ids::{DeviceId, IdError, SpotId, UavId, validate_id};
use crate::messages::SpotRef;

/// The default key prefix.
pub const DEFAULT_PREFIX: &str = "swarm";
/// The chunk after the prefix of the by-area spot keys; verbatim (`@`), so no wildcard matches it.
pub const AREA_CHUNK: &str = "@area";

/// Why a prefix or a key could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("key prefix {prefix:?} is not usable: {why}")]
    BadPrefix { prefix: String, why: String },
    #[error("key {key:?} is not under the prefix {prefix:?}")]
    OtherPrefix { key: String, prefix: String },
    #[error("key {key:?} does not match any ultraspot topic")]
    UnknownTopic { key: String },
    #[error("key {key:?} has a bad id: {source}")]
    BadId {
        key: String,
        #[source]
        source: IdError,
    },
}

/// A parsed key: which topic, and the ids in it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Topic {
    Pose {
        uav: UavId,
    },
    WiWi {
        uav: UavId,
        device: DeviceId,
    },
    Spot {
        owner: UavId,
        spot: SpotId,
    },
    Estimate {
        uav: UavId,
        spot: SpotRef,
    },
    Plan {
        uav: UavId,
    },
    Schedule {
        owner: UavId,
    },
    Trigger {
        uav: UavId,
    },
    Guidance {
        uav: UavId,
    },
    Alive {
        uav: UavId,
    },
    /// Where a UAV's Wi-Wi antennas sit ([`crate::Devices`]).
    Devices {
        uav: UavId,
    },
    /// A spot announcement as put under the cell of its centre.
    AreaSpot {
        cell: Cell,
        owner: UavId,
        spot: SpotId,
    },
}

/// Builds and parses the keys under one prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Default for Keys {
    fn default() -> Self {
        Keys { prefix: DEFAULT_PREFIX.to_owned() }
    }
}

impl Keys {
    /// Keys under `prefix`: one or more `/`-separated chunks, each a valid id (no wildcards,
    /// no `$`, no empty chunk, no leading or trailing `/`).
    pub fn new(prefix: &str) -> Result<Keys, KeyError> {
        let bad = |why: String| KeyError::BadPrefix { prefix: prefix.to_owned(), why };
        if prefix.is_empty() {
            return Err(bad("it is empty".into()));
        }
        for chunk in prefix.split('/') {
            validate_id(chunk).map_err(|e| bad(format!("chunk {chunk:?}: {e}")))?;
        }
        Ok(Keys { prefix: prefix.to_owned() })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn pose(&self, uav: &UavId) -> String {
        format!("{}/{uav}/pose", self.prefix)
    }

    pub fn wiwi(&self, uav: &UavId, device: &DeviceId) -> String {
        format!("{}/{uav}/wiwi/{device}", self.prefix)
    }

    pub fn spot(&self, owner: &UavId, spot: &SpotId) -> String {
        format!("{}/{owner}/spot/{spot}", self.prefix)
    }

    pub fn estimate(&self, uav: &UavId, spot: &SpotRef) -> String {
        format!("{}/{uav}/estimate/{}/{}", self.prefix, spot.owner, spot.spot)
    }

    pub fn plan(&self, uav: &UavId) -> String {
        format!("{}/{uav}/plan", self.prefix)
    }

    pub fn schedule(&self, owner: &UavId) -> String {
        format!("{}/{owner}/schedule", self.prefix)
    }

    pub fn trigger(&self, uav: &UavId) -> String {
        format!("{}/{uav}/trigger", self.prefix)
    }

    pub fn guidance(&self, uav: &UavId) -> String {
        format!("{}/{uav}/guidance", self.prefix)
    }

    pub fn alive(&self, uav: &UavId) -> String {
        format!("{}/{uav}/alive", self.prefix)
    }

    pub fn devices(&self, uav: &UavId) -> String {
        format!("{}/{uav}/devices", self.prefix)
    }

    pub fn area_spot(&self, cell: Cell, owner: &UavId, spot: &SpotId) -> String {
        format!("{}/{AREA_CHUNK}/{cell}/{owner}/{spot}", self.prefix)
    }

    /// Every spot announcement under one cell: `<prefix>/@area/<cell>/*/*`.
    pub fn area_spots(&self, cell: Cell) -> String {
        format!("{}/{AREA_CHUNK}/{cell}/*/*", self.prefix)
    }

    /// Every spot announcement of every owner: `<prefix>/*/spot/*`.
    pub fn all_spots(&self) -> String {
        format!("{}/*/spot/*", self.prefix)
    }

    /// Every liveliness token: `<prefix>/*/alive`.
    pub fn all_alive(&self) -> String {
        format!("{}/*/alive", self.prefix)
    }

    /// Every wiwi sample of one UAV: `<prefix>/<uav>/wiwi/*`.
    pub fn all_wiwi(&self, uav: &UavId) -> String {
        format!("{}/{uav}/wiwi/*", self.prefix)
    }

    /// Everything of the swarm: `<prefix>/**`.
    pub fn everything(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// Which topic `key` is, with its ids.
    pub fn parse(&self, key: &str) -> Result<Topic, KeyError> {
        let rest = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix('/'))
            .ok_or_else(|| KeyError::OtherPrefix { key: key.to_owned(), prefix: self.prefix.clone() })?;
        let chunks: Vec<&str> = rest.split('/').collect();
        let bad_id = |source| KeyError::BadId { key: key.to_owned(), source };
        let uav = |s: &str| UavId::new(s).map_err(bad_id);
        let topic = match chunks.as_slice() {
            [u, "pose"] => Topic::Pose { uav: uav(u)? },
            [u, "wiwi", d] => Topic::WiWi { uav: uav(u)?, device: DeviceId::new(*d).map_err(bad_id)? },
            [u, "spot", s] => Topic::Spot { owner: uav(u)?, spot: SpotId::new(*s).map_err(bad_id)? },
            [u, "estimate", o, s] => Topic::Estimate {
                uav: uav(u)?,
                spot: SpotRef { owner: uav(o)?, spot: SpotId::new(*s).map_err(bad_id)? },
            },
            [u, "plan"] => Topic::Plan { uav: uav(u)? },
            [u, "schedule"] => Topic::Schedule { owner: uav(u)? },
            [u, "trigger"] => Topic::Trigger { uav: uav(u)? },
            [u, "guidance"] => Topic::Guidance { uav: uav(u)? },
            [u, "alive"] => Topic::Alive { uav: uav(u)? },
            [u, "devices"] => Topic::Devices { uav: uav(u)? },
            [AREA_CHUNK, c, o, s] => Topic::AreaSpot {
                cell: c.parse().map_err(|_| KeyError::UnknownTopic { key: key.to_owned() })?,
                owner: uav(o)?,
                spot: SpotId::new(*s).map_err(bad_id)?,
            },
            _ => return Err(KeyError::UnknownTopic { key: key.to_owned() }),
        };
        Ok(topic)
    }

    /// The key a topic is published on; the inverse of [`Keys::parse`].
    pub fn key(&self, topic: &Topic) -> String {
        match topic {
            Topic::Pose { uav } => self.pose(uav),
            Topic::WiWi { uav, device } => self.wiwi(uav, device),
            Topic::Spot { owner, spot } => self.spot(owner, spot),
            Topic::Estimate { uav, spot } => self.estimate(uav, spot),
            Topic::Plan { uav } => self.plan(uav),
            Topic::Schedule { owner } => self.schedule(owner),
            Topic::Trigger { uav } => self.trigger(uav),
            Topic::Guidance { uav } => self.guidance(uav),
            Topic::Alive { uav } => self.alive(uav),
            Topic::Devices { uav } => self.devices(uav),
            Topic::AreaSpot { cell, owner, spot } => self.area_spot(*cell, owner, spot),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uav(s: &str) -> UavId {
        UavId::new(s).unwrap()
    }

    #[test]
    fn builds_the_documented_layout() {
        let k = Keys::default();
        let a = uav("uav-a");
        let spot = SpotRef { owner: uav("gs"), spot: SpotId::new("s1").unwrap() };
        assert_eq!(k.pose(&a), "swarm/uav-a/pose");
        assert_eq!(k.wiwi(&a, &DeviceId::new("fl").unwrap()), "swarm/uav-a/wiwi/fl");
        assert_eq!(k.spot(&spot.owner, &spot.spot), "swarm/gs/spot/s1");
        assert_eq!(k.estimate(&a, &spot), "swarm/uav-a/estimate/gs/s1");
        assert_eq!(k.plan(&a), "swarm/uav-a/plan");
        assert_eq!(k.schedule(&a), "swarm/uav-a/schedule");
        assert_eq!(k.trigger(&a), "swarm/uav-a/trigger");
        assert_eq!(k.guidance(&a), "swarm/uav-a/guidance");
        assert_eq!(k.alive(&a), "swarm/uav-a/alive");
        assert_eq!(k.devices(&a), "swarm/uav-a/devices");
        assert_eq!(k.all_spots(), "swarm/*/spot/*");
        let cell = Cell { east: -1, north: 2 };
        assert_eq!(k.area_spot(cell, &spot.owner, &spot.spot), "swarm/@area/e-1n2/gs/s1");
        assert_eq!(k.area_spots(cell), "swarm/@area/e-1n2/*/*");
        assert_eq!(k.everything(), "swarm/**");
    }

    #[test]
    fn parse_inverts_build_under_a_multi_chunk_prefix() {
        let k = Keys::new("site-3/swarm").unwrap();
        let a = uav("b");
        let spot = SpotRef { owner: uav("a"), spot: SpotId::new("beam.0").unwrap() };
        for topic in [
            Topic::Pose { uav: a.clone() },
            Topic::WiWi { uav: a.clone(), device: DeviceId::new("2").unwrap() },
            Topic::Spot { owner: a.clone(), spot: spot.spot.clone() },
            Topic::Estimate { uav: a.clone(), spot: spot.clone() },
            Topic::Plan { uav: a.clone() },
            Topic::Schedule { owner: a.clone() },
            Topic::Trigger { uav: a.clone() },
            Topic::Guidance { uav: a.clone() },
            Topic::Alive { uav: a.clone() },
            Topic::Devices { uav: a.clone() },
            Topic::AreaSpot { cell: Cell { east: 0, north: -7 }, owner: a, spot: spot.spot },
        ] {
            let key = k.key(&topic);
            assert!(key.starts_with("site-3/swarm/"), "{key}");
            assert_eq!(k.parse(&key), Ok(topic));
        }
    }

    #[test]
    fn rejects_bad_prefixes_and_keys() {
        for p in ["", "/swarm", "swarm/", "a//b", "swarm/*", "swarm/**", "$swarm", "sw arm"] {
            assert!(Keys::new(p).is_err(), "{p:?}");
        }
        let k = Keys::default();
        assert!(matches!(k.parse("other/a/pose"), Err(KeyError::OtherPrefix { .. })));
        assert!(matches!(k.parse("swarmy/a/pose"), Err(KeyError::OtherPrefix { .. })));
        assert!(matches!(k.parse("swarm/a/pose/extra"), Err(KeyError::UnknownTopic { .. })));
        assert!(matches!(k.parse("swarm/a/velocity"), Err(KeyError::UnknownTopic { .. })));
        assert!(matches!(k.parse("swarm/*/pose"), Err(KeyError::BadId { .. })));
        assert!(matches!(k.parse("swarm//pose"), Err(KeyError::BadId { .. })));
        assert!(matches!(k.parse("swarm/@area/x1y2/a/s1"), Err(KeyError::UnknownTopic { .. })));
        assert!(matches!(k.parse("swarm/@area/e1n2/a"), Err(KeyError::UnknownTopic { .. })));
    }
}
