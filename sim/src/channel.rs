//! The Wi-Wi radio link from one slave device to its peer's master.
//!
//! Geometry is exact: the slave antenna is the device's body offset rotated by the UAV's
//! attitude, the master antenna likewise on the peer. From the true distance d (m):
//!
//! - phase φ = wrap(φ₀ − 2π·d/λ + n), wrapped to (−π, π] (SPEC §3), φ₀ a per-device offset and
//!   n Gaussian noise that grows under shadowing (the paper's "sudden phase shifts");
//! - RSSI = R₁ − 10·η·log₁₀(d / 1 m) − A + n, log-distance path loss minus the body
//!   shadowing A (dB) for the direction of the master seen from the antenna;
//! - loss: a Gilbert–Elliott chain whose share of time in the bad state rises with
//!   shadowing, so losses come in bursts and are device-specific, plus every report below the
//!   receiver sensitivity;
//! - 20 Hz reports on sequence numbers (a loss is a missing seq), stamped on the common clock
//!   with a per-device constant offset and jitter.

use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::validate::{RSSI_MAX_DBM, RSSI_MIN_DBM};
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Enu, Quaternion, UavId, WIWI_WAVELENGTH_M, WiWiSample,
};

use crate::noise::{gaussian, stream};
use crate::scenario::{Scenario, Timebase};
use crate::simulation::Source;
use crate::world::{UavState, World};

/// Parameters of every Wi-Wi link of a scenario (`[channel]` in the file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelConfig {
    /// Report rate of every device, Hz.
    pub rate_hz: f64,
    /// Carrier wavelength, m.
    pub wavelength_m: f64,
    /// Phase noise of an unshadowed link, rad (1σ; 0.05 rad is 2.6 mm of range).
    pub phase_noise_rad: f64,
    /// Phase noise added at full shadow, rad (1σ).
    pub shadow_phase_noise_rad: f64,
    /// RSSI at 1 m without shadowing, dBm.
    pub rssi_at_1m_dbm: f64,
    /// Path-loss exponent η (2 in free space).
    pub path_loss_exponent: f64,
    /// RSSI noise, dB (1σ).
    pub rssi_noise_db: f64,
    /// Reports below this RSSI are never received, dBm.
    pub sensitivity_dbm: f64,
    /// Radius of the sphere that stands for the UAV body, m.
    pub body_radius_m: f64,
    /// Attenuation when the body sphere blocks the line of sight, dB.
    pub body_shadow_db: f64,
    /// Width of the soft edge of the body shadow, in miss distance, m.
    pub body_shadow_edge_m: f64,
    /// Width of the soft edge of a shadow sector, °.
    pub sector_edge_deg: f64,
    /// Attenuation at which the link counts as fully shadowed for loss and phase noise, dB.
    pub full_shadow_db: f64,
    /// Loss probability of a report in the good state.
    pub loss_good: f64,
    /// Loss probability of a report in the bad state.
    pub loss_bad: f64,
    /// Long-run share of time in the bad state of an unshadowed link.
    pub bad_share_clear: f64,
    /// Long-run share of time in the bad state of a fully shadowed link.
    pub bad_share_shadowed: f64,
    /// Mean length of a bad-state burst, s.
    pub mean_burst_s: f64,
    /// Timestamp jitter of a report, ns (1σ, clipped at 3σ).
    pub timestamp_jitter_ns: f64,
    /// Constant clock offset of a device from the common clock, ns (1σ over devices).
    pub clock_offset_ns: f64,
}

impl Default for ChannelConfig {
    fn default() -> Self {
        ChannelConfig {
            rate_hz: 20.0,
            wavelength_m: WIWI_WAVELENGTH_M,
            phase_noise_rad: 0.05,
            shadow_phase_noise_rad: 0.5,
            // −38 dBm at 1 m with η = 2.2 gives −65 dBm at the chamber's 16.67 m and −57 dBm
            // at the 7.07 m closest approach of the fly-bys, as in the paper.
            rssi_at_1m_dbm: -38.0,
            path_loss_exponent: 2.2,
            rssi_noise_db: 1.5,
            sensitivity_dbm: -95.0,
            // Centre body, battery and payload box of a 1.2 m hexacopter: it hides an antenna
            // under a rear arm from a master straight ahead.
            body_radius_m: 0.35,
            // The chamber's −65 → −85 dB drop.
            body_shadow_db: 20.0,
            body_shadow_edge_m: 0.05,
            sector_edge_deg: 3.0,
            full_shadow_db: 20.0,
            loss_good: 0.02,
            loss_bad: 0.95,
            // Loss rate 0.15·0.95 + 0.85·0.02 ≈ 16 % clear, 0.85·0.95 + 0.15·0.02 ≈ 81 %
            // shadowed: the paper's 20–80 % per device.
            bad_share_clear: 0.15,
            bad_share_shadowed: 0.85,
            mean_burst_s: 0.5,
            timestamp_jitter_ns: 200_000.0,
            clock_offset_ns: 10.0,
        }
    }
}

impl ChannelConfig {
    /// Long-run share of time in the bad state at shadow level `shadow` (0 clear … 1 full).
    pub fn bad_share(&self, shadow: f64) -> f64 {
        self.bad_share_clear + (self.bad_share_shadowed - self.bad_share_clear) * shadow.clamp(0.0, 1.0)
    }

    /// Long-run loss rate of a link held at shadow level `shadow`, ignoring sensitivity.
    pub fn expected_loss_rate(&self, shadow: f64) -> f64 {
        let bad = self.bad_share(shadow);
        bad * self.loss_bad + (1.0 - bad) * self.loss_good
    }

    /// The same channel with the long-run loss rate of an unshadowed link set to `loss`
    /// (0–1), for loss sweeps. Bursts keep their length and the good/bad loss
    /// probabilities; what changes is the share of time in bad bursts. A shadowed link never
    /// loses less than a clear one. Rates outside what the two states can make are clamped.
    pub fn with_clear_loss(&self, loss: f64) -> ChannelConfig {
        let span = (self.loss_bad - self.loss_good).max(f64::EPSILON);
        let share = ((loss - self.loss_good) / span).clamp(0.0, 1.0);
        ChannelConfig {
            bad_share_clear: share,
            bad_share_shadowed: self.bad_share_shadowed.max(share),
            ..self.clone()
        }
    }

    /// Mean RSSI without shadowing at distance `distance_m` (m), dBm.
    pub fn path_rssi_dbm(&self, distance_m: f64) -> f64 {
        self.rssi_at_1m_dbm - 10.0 * self.path_loss_exponent * distance_m.max(1e-3).log10()
    }

    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((f.to_owned(), p.to_owned()));
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("wavelength_m", self.wavelength_m),
            ("mean_burst_s", self.mean_burst_s),
            ("full_shadow_db", self.full_shadow_db),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, "must be a positive number");
            }
        }
        for (name, v) in [
            ("loss_good", self.loss_good),
            ("loss_bad", self.loss_bad),
            ("bad_share_clear", self.bad_share_clear),
            ("bad_share_shadowed", self.bad_share_shadowed),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, "must be a probability in 0…1");
            }
        }
        for (name, v) in [
            ("phase_noise_rad", self.phase_noise_rad),
            ("shadow_phase_noise_rad", self.shadow_phase_noise_rad),
            ("rssi_noise_db", self.rssi_noise_db),
            ("body_radius_m", self.body_radius_m),
            ("body_shadow_db", self.body_shadow_db),
            ("timestamp_jitter_ns", self.timestamp_jitter_ns),
            ("clock_offset_ns", self.clock_offset_ns),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        if self.timestamp_jitter_ns * 3.0 >= 0.5e9 / self.rate_hz {
            return bad("timestamp_jitter_ns", "must stay below a sixth of the report period");
        }
        Ok(())
    }
}

/// A body-frame direction range in which an arm or a propeller shadows an antenna.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadowSector {
    /// Centre of the sector, ° counter-clockwise from the body's forward axis, seen from above.
    pub azimuth_deg: f64,
    /// Full width of the sector, °.
    pub width_deg: f64,
    /// Attenuation inside the sector, dB.
    pub depth_db: f64,
}

/// Wraps an angle to (−π, π], rad.
pub fn wrap_phase(rad: f64) -> f64 {
    PI - (PI - rad).rem_euclid(TAU)
}

/// What the geometry of a link gives at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkGeometry {
    /// Slave antenna to master antenna, m.
    pub distance_m: f64,
    /// Shadowing, dB.
    pub attenuation_db: f64,
}

/// The body shadowing (dB) of an antenna at body offset `offset` on a UAV with attitude
/// `attitude`, looking along the ENU direction `toward` (any length) at the master.
pub fn shadowing_db(
    config: &ChannelConfig,
    attitude: &Quaternion,
    offset: &BodyVector,
    sectors: &[ShadowSector],
    toward: &Enu,
) -> f64 {
    // The master's direction in the body frame: rotate by the conjugate attitude.
    let inverse = Quaternion { w: attitude.w, x: -attitude.x, y: -attitude.y, z: -attitude.z };
    let u = inverse.rotate(&BodyVector::new(toward.east, toward.north, toward.up));
    let u = u.scale(1.0 / u.norm().max(f64::MIN_POSITIVE));
    let p = Enu::new(offset.forward, offset.left, offset.up);
    // The line of sight passes the body centre only if the centre lies ahead along it.
    let ahead = -p.dot(&u);
    let body = if ahead > 0.0 {
        let miss = p.add(&u.scale(ahead)).norm();
        let edge = config.body_shadow_edge_m.max(1e-6);
        ((config.body_radius_m - miss) / edge + 0.5).clamp(0.0, 1.0) * config.body_shadow_db
    } else {
        0.0
    };
    let azimuth_deg = u.north.atan2(u.east).to_degrees();
    let edge = config.sector_edge_deg.max(1e-6);
    let sectors: f64 = sectors
        .iter()
        .map(|s| {
            let off = wrap_phase((azimuth_deg - s.azimuth_deg).to_radians()).to_degrees().abs();
            ((s.width_deg / 2.0 - off) / edge + 0.5).clamp(0.0, 1.0) * s.depth_db
        })
        .sum();
    body + sectors
}

/// One slave device and the state of its link: a source of `wiwi` records.
pub struct WiWiDevice {
    pub uav: UavId,
    pub device: DeviceId,
    pub peer: UavId,
    uav_index: usize,
    peer_index: usize,
    offset: BodyVector,
    master: BodyVector,
    sectors: Vec<ShadowSector>,
    config: ChannelConfig,
    timebase: Timebase,
    /// φ₀, rad.
    phase_offset_rad: f64,
    /// Where in the report period this device samples, s.
    slot_offset_s: f64,
    /// ns.
    clock_offset_ns: f64,
    /// Next report slot (its seq).
    slot: u64,
    /// Last slot, exclusive.
    slots: u64,
    bad: bool,
    rng: ChaCha8Rng,
}

impl WiWiDevice {
    /// Every slave device of a scenario, in file order.
    pub fn all(scenario: &Scenario, world: &World, seed: u64, duration_s: f64) -> Vec<WiWiDevice> {
        let mut devices = Vec::new();
        for uav in &scenario.uavs {
            for spec in &uav.devices {
                let (Some(uav_index), Some(peer_index)) = (world.index(&uav.id), world.index(&spec.peer))
                else {
                    continue;
                };
                let Some(master) = scenario.uav(&spec.peer).and_then(|p| p.master) else { continue };
                let config = scenario.channel.clone();
                let mut rng = stream(seed, &format!("{}/{}", uav.id.as_str(), spec.id.as_str()), "wiwi");
                let period_s = 1.0 / config.rate_hz;
                devices.push(WiWiDevice {
                    uav: uav.id.clone(),
                    device: spec.id.clone(),
                    peer: spec.peer.clone(),
                    uav_index,
                    peer_index,
                    offset: spec.offset,
                    master,
                    sectors: spec.sectors.clone(),
                    timebase: scenario.timebase(),
                    phase_offset_rad: wrap_phase(rng.random::<f64>() * TAU),
                    slot_offset_s: rng.random::<f64>() * period_s,
                    clock_offset_ns: gaussian(&mut rng) * config.clock_offset_ns,
                    slot: 0,
                    slots: (duration_s * config.rate_hz).floor() as u64,
                    bad: false,
                    config,
                    rng,
                });
            }
        }
        devices
    }

    /// Distance and shadowing of this link given both UAVs' states.
    pub fn geometry(&self, slave: &UavState, master: &UavState) -> LinkGeometry {
        let antenna = slave.body_point(&self.offset);
        let toward = master.body_point(&self.master).sub(&antenna);
        LinkGeometry {
            distance_m: toward.norm(),
            attenuation_db: shadowing_db(&self.config, &slave.attitude, &self.offset, &self.sectors, &toward),
        }
    }

    /// The next report slot: `Some(sample)` if it got through, `None` if lost.
    fn report(&mut self, world: &World, slot: u64) -> Option<WiWiSample> {
        let c = &self.config;
        let t_s = (slot as f64 + self.slot_offset_s * c.rate_hz) / c.rate_hz;
        let link = self.geometry(&world.state(self.uav_index, t_s), &world.state(self.peer_index, t_s));
        let shadow = (link.attenuation_db / c.full_shadow_db).clamp(0.0, 1.0);
        // Gilbert–Elliott: leave the bad state after a mean burst; enter it at the rate that
        // gives the configured long-run bad share for the current shadowing.
        let leave = (1.0 / (c.mean_burst_s * c.rate_hz)).min(1.0);
        let share = c.bad_share(shadow);
        let enter = if share >= 1.0 { 1.0 } else { (leave * share / (1.0 - share)).min(1.0) };
        self.bad = self.rng.random::<f64>() < if self.bad { 1.0 - leave } else { enter };
        let lost = self.rng.random::<f64>() < if self.bad { c.loss_bad } else { c.loss_good };
        let noise_rad = gaussian(&mut self.rng) * (c.phase_noise_rad + shadow * c.shadow_phase_noise_rad);
        let rssi = c.path_rssi_dbm(link.distance_m) - link.attenuation_db
            + gaussian(&mut self.rng) * c.rssi_noise_db;
        let jitter_ns = (gaussian(&mut self.rng) * c.timestamp_jitter_ns)
            .clamp(-3.0 * c.timestamp_jitter_ns, 3.0 * c.timestamp_jitter_ns);
        if lost || rssi < c.sensitivity_dbm {
            return None;
        }
        Some(WiWiSample {
            uav: self.uav.clone(),
            device: self.device.clone(),
            peer: self.peer.clone(),
            seq: slot as u32,
            time: self.timebase.time(t_s + (self.clock_offset_ns + jitter_ns) * 1e-9),
            phase_rad: wrap_phase(self.phase_offset_rad - TAU * link.distance_m / c.wavelength_m + noise_rad),
            rssi_dbm: rssi.clamp(RSSI_MIN_DBM, RSSI_MAX_DBM),
        })
    }
}

impl Source for WiWiDevice {
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)> {
        while self.slot < self.slots {
            let slot = self.slot;
            self.slot += 1;
            if let Some(sample) = self.report(world, slot) {
                return Some((sample.time, LogRecord::Wiwi(sample)));
            }
        }
        None
    }
}
