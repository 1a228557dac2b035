//! The spots a UAV offers as an owner (`[[spot]]` of `agent.toml`) and their announcements.

use serde::{Deserialize, Serialize};
use ultraspot_protocol::messages::{MAX_MOUNT_OFFSET_M, MAX_SPOT_HALF_SIZE_M, MIN_SPOT_RANGE_M};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::{CommonTime, Enu, SpotAnnouncement, SpotId, UavId};

/// How long an announcement of a spot without `valid_until_unix_s` stays valid, ns. Owners
/// re-announce at 1 Hz, so a spot of an owner that vanished leaves every book within this time
/// even if its liveliness token is never seen to go. It must exceed how far ahead visitors
/// negotiate ([`crate::coordinator::CoordinatorConfig::negotiation_horizon_ns`], 20 s): an
/// owner refuses windows beyond a spot's validity.
pub const ROLLING_VALIDITY_NS: i64 = 60 * NANOS_PER_SEC;

/// An ultra-spot this UAV offers (`[[spot]]`), either carried by the UAV (`transmitter`, then
/// `axis` and `range_m`: the spot moves with the UAV, as a gimbal-stabilised beam does) or
/// fixed in the frame (`beam_origin`, then `centre` or `axis` and `range_m`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpotConfig {
    pub id: SpotId,
    /// Carried: the 60 GHz transmitter from the body centre, m, ENU (not rotated with the
    /// body: the gimbal keeps the beam's direction).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transmitter: Option<Enu>,
    /// Fixed: the 60 GHz transmitter, m, ENU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub beam_origin: Option<Enu>,
    /// Fixed: the spot centre, m, ENU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub centre: Option<Enu>,
    /// Beam direction, ENU (any length), with `range_m`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub axis: Option<Enu>,
    /// Distance from the transmitter to the spot centre along `axis`, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range_m: Option<f64>,
    /// Radius across the beam, m (the paper's w).
    #[serde(default = "default_half_width")]
    pub half_width_m: f64,
    /// Half extent along the beam, m.
    #[serde(default = "default_half_depth")]
    pub half_depth_m: f64,
    /// Start of availability, Unix time on the common clock, s. Absent: from now on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub valid_from_unix_s: Option<f64>,
    /// End of availability, Unix time on the common clock, s. Absent: rolling, see
    /// [`ROLLING_VALIDITY_NS`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub valid_until_unix_s: Option<f64>,
}

fn default_half_width() -> f64 {
    0.9
}
fn default_half_depth() -> f64 {
    1.0
}

impl SpotConfig {
    /// The spot centre from the transmitter, m, ENU.
    fn aim(&self) -> Enu {
        match (self.beam_origin, self.centre, self.axis, self.range_m) {
            (Some(origin), Some(centre), _, _) => centre.sub(&origin),
            (_, None, Some(axis), Some(range_m)) => axis.scale(range_m / axis.norm()),
            // `check` refuses the other combinations.
            _ => Enu::ZERO,
        }
    }

    /// The transmitter, m, ENU, with the body centre at `body` (m, ENU).
    fn beam_origin_at(&self, body: &Enu) -> Enu {
        match (self.transmitter, self.beam_origin) {
            (Some(offset), _) => body.add(&offset),
            (None, Some(origin)) => origin,
            (None, None) => *body,
        }
    }

    /// Whether the spot moves with its UAV.
    pub fn is_carried(&self) -> bool {
        self.transmitter.is_some()
    }

    /// The announcement of this spot by `owner` at `now` with the body centre at `body` (m,
    /// ENU: the latest pose, or the route's plan before the first), offered since `since`
    /// (when the agent started). Without configured bounds it is valid from `since` (fixed, so
    /// that a window already granted stays inside it) until a rolling [`ROLLING_VALIDITY_NS`]
    /// after `now`.
    pub fn announcement(
        &self,
        owner: &UavId,
        epoch: u32,
        since: CommonTime,
        now: CommonTime,
        body: &Enu,
    ) -> SpotAnnouncement {
        let from = self.valid_from_unix_s.map_or(since, CommonTime::from_secs_f64);
        let beam_origin = self.beam_origin_at(body);
        SpotAnnouncement {
            owner: owner.clone(),
            spot: self.id.clone(),
            epoch,
            beam_origin,
            centre: beam_origin.add(&self.aim()),
            half_width_m: self.half_width_m,
            half_depth_m: self.half_depth_m,
            valid_from: from,
            valid_until: self
                .valid_until_unix_s
                .map_or(now.max(from) + ROLLING_VALIDITY_NS, CommonTime::from_secs_f64),
            withdrawn: false,
            transmitter_offset: self.transmitter,
        }
    }

    /// Checks the settings; on error, the field at fault and what is wrong with it.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let positions = [self.transmitter, self.beam_origin, self.centre, self.axis];
        if positions.iter().flatten().any(|p| !p.is_finite()) {
            return Err(("beam_origin", "positions must be finite, m".into()));
        }
        match (self.transmitter, self.beam_origin) {
            (Some(t), None) => {
                if self.centre.is_some() {
                    return Err((
                        "centre",
                        "a carried spot (`transmitter`) is aimed by `axis` and `range_m`".into(),
                    ));
                }
                if [t.east, t.north, t.up].iter().any(|v| v.abs() > MAX_MOUNT_OFFSET_M) {
                    return Err((
                        "transmitter",
                        format!("must be within {MAX_MOUNT_OFFSET_M} m of the body centre"),
                    ));
                }
            }
            (None, Some(_)) => {}
            _ => {
                return Err((
                    "beam_origin",
                    "give `transmitter` (carried) or `beam_origin` (fixed), not both".into(),
                ));
            }
        }
        match (self.centre, self.axis, self.range_m) {
            (Some(_), None, None) => {}
            (None, Some(axis), Some(range_m)) => {
                if axis.norm() == 0.0 {
                    return Err(("axis", "must not be zero".into()));
                }
                if !range_m.is_finite() {
                    return Err(("range_m", "must be finite, m".into()));
                }
            }
            _ => return Err(("centre", "give `centre`, or `axis` and `range_m`".into())),
        }
        if self.aim().norm() < MIN_SPOT_RANGE_M {
            return Err(("centre", format!("must be at least {MIN_SPOT_RANGE_M} m from the transmitter")));
        }
        for (field, v) in [("half_width_m", self.half_width_m), ("half_depth_m", self.half_depth_m)] {
            if !(v > 0.0 && v <= MAX_SPOT_HALF_SIZE_M) {
                return Err((field, format!("must be > 0 and ≤ {MAX_SPOT_HALF_SIZE_M} m")));
            }
        }
        for (field, t) in
            [("valid_from_unix_s", self.valid_from_unix_s), ("valid_until_unix_s", self.valid_until_unix_s)]
        {
            if t.is_some_and(|t| !(t >= 0.0 && t.is_finite())) {
                return Err((field, "must be a Unix time ≥ 0 s".into()));
            }
        }
        if let (Some(from), Some(until)) = (self.valid_from_unix_s, self.valid_until_unix_s)
            && from >= until
        {
            return Err(("valid_until_unix_s", "must be after valid_from_unix_s".into()));
        }
        Ok(())
    }
}
