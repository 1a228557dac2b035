//! The Wi-Wi radio link from one slave device to its peer's master.
//!
//! Geometry is exact: the slave antenna is the device's body offset rotated by the UAV's
//! attitude, the master antenna likewise on the peer. From the true distance d (m):
//!
//! - phase φ = wrap(φ₀ − 2π·d/λ + n), wrapped to (−π, π] (SPEC §3), φ₀ a per-device offset and
//!   n Gaussian noise that grows under shadowing (the paper's "sudden phase shifts");
//! - RSSI = R₁ − 10·η·log₁₀(d / 1 m) − A + n, log-distance path loss minus the body
//!   shadowing A (dB) for the direction of the master seen from the antenna;
//! - both rippled by the ground's reflection ([`crate::multipath`]), a function of where the
//!   two antennas are;
//! - loss: a Gilbert–Elliott chain whose share of time in the bad state rises with
//!   shadowing, so losses come in bursts and are device-specific, plus every report below the
//!   receiver sensitivity;
//! - 20 Hz reports on sequence numbers (a loss is a missing seq), stamped on the common clock
//!   with a per-device constant offset and jitter.

use std::f64::consts::{PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::validate::{RSSI_MAX_DBM, RSSI_MIN_DBM};
use ultraspot_protocol::{BodyVector, CommonTime, DeviceId, Enu, Quaternion, UavId, WiWiSample};

pub use crate::config::{ChannelConfig, ShadowSector};
use crate::multipath::{Ground, Ripple};
use crate::noise::{gaussian, stream};
use crate::scenario::{Scenario, Timebase, UavSpec};
use crate::source::Source;
use crate::world::{UavState, World};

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
    /// The ground's reflection.
    pub ripple: Ripple,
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
    ground: Option<Ground>,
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
    /// Reports lost in a row so far.
    lost_in_a_row: u32,
    rng: ChaCha8Rng,
    /// Draws of the phase jumps only, so that switching them on leaves the rest of the run
    /// as it was.
    jump_rng: ChaCha8Rng,
}

impl WiWiDevice {
    /// Every slave device of a scenario, in file order: [`WiWiDevice::of_uavs`] with its
    /// UAVs, its `[channel]` and its timebase.
    pub fn all(scenario: &Scenario, world: &World, seed: u64, duration_s: f64) -> Vec<WiWiDevice> {
        WiWiDevice::of_uavs(&scenario.uavs, &scenario.channel, scenario.timebase(), world, seed, duration_s)
    }

    /// Every slave device of `uavs` (in their order) whose peer is one of `uavs` with a
    /// master antenna, each reporting over `channel` for `duration_s` s.
    pub fn of_uavs(
        uavs: &[UavSpec],
        channel: &ChannelConfig,
        timebase: Timebase,
        world: &World,
        seed: u64,
        duration_s: f64,
    ) -> Vec<WiWiDevice> {
        let mut devices = Vec::new();
        for uav in uavs {
            for spec in &uav.devices {
                let (Some(uav_index), Some(peer_index)) = (world.index(&uav.id), world.index(&spec.peer))
                else {
                    continue;
                };
                let Some(master) = uavs.iter().find(|p| p.id == spec.peer).and_then(|p| p.master) else {
                    continue;
                };
                let config = channel.clone();
                let name = format!("{}/{}", uav.id.as_str(), spec.id.as_str());
                let mut rng = stream(seed, &name, "wiwi");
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
                    timebase,
                    phase_offset_rad: wrap_phase(rng.random::<f64>() * TAU),
                    slot_offset_s: rng.random::<f64>() * period_s,
                    clock_offset_ns: gaussian(&mut rng) * config.clock_offset_ns,
                    slot: 0,
                    slots: (duration_s * config.rate_hz).floor() as u64,
                    bad: false,
                    lost_in_a_row: 0,
                    ground: Ground::of(&config),
                    config,
                    rng,
                    jump_rng: stream(seed, &name, "phase-jump"),
                });
            }
        }
        devices
    }

    /// Distance, shadowing and ground ripple of this link given both UAVs' states.
    pub fn geometry(&self, slave: &UavState, master: &UavState) -> LinkGeometry {
        let antenna = slave.body_point(&self.offset);
        let far = master.body_point(&self.master);
        let toward = far.sub(&antenna);
        LinkGeometry {
            distance_m: toward.norm(),
            attenuation_db: shadowing_db(&self.config, &slave.attitude, &self.offset, &self.sectors, &toward),
            ripple: self.ground.map_or(Ripple::NONE, |ground| ground.ripple(&antenna, &far)),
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
            + link.ripple.gain_db
            + gaussian(&mut self.rng) * c.rssi_noise_db;
        let jitter_ns = (gaussian(&mut self.rng) * c.timestamp_jitter_ns)
            .clamp(-3.0 * c.timestamp_jitter_ns, 3.0 * c.timestamp_jitter_ns);
        if lost || rssi < c.sensitivity_dbm {
            self.lost_in_a_row = self.lost_in_a_row.saturating_add(1);
            return None;
        }
        // Back after a gap that broke the lock: maybe with a new phase offset.
        if c.phase_jump_after_lost > 0
            && self.lost_in_a_row >= c.phase_jump_after_lost
            && self.jump_rng.random::<f64>() < c.phase_jump_probability
        {
            self.phase_offset_rad = wrap_phase(self.jump_rng.random::<f64>() * TAU);
        }
        self.lost_in_a_row = 0;
        Some(WiWiSample {
            uav: self.uav.clone(),
            device: self.device.clone(),
            peer: self.peer.clone(),
            seq: slot as u32,
            time: self.timebase.time(t_s + (self.clock_offset_ns + jitter_ns) * 1e-9),
            phase_rad: wrap_phase(
                self.phase_offset_rad - TAU * link.distance_m / c.wavelength_m
                    + link.ripple.phase_rad
                    + noise_rad,
            ),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WindConfig;
    use crate::scenario::{DeviceSpec, RouteSpec};

    /// A UAV hovering at `at`, facing east.
    fn hover(id: &str, at: [f64; 3]) -> UavSpec {
        UavSpec {
            id: UavId::new(id).unwrap(),
            route: RouteSpec { waypoints: vec![at], start_s: 0.0, speed_m_s: 1.0, accel_m_s2: 0.5 },
            yaw_deg: None,
            yaw_rate_deg_s: 0.0,
            wind: None,
            master: None,
            receiver: BodyVector::default(),
            devices: vec![],
        }
    }

    /// Master `a` 10 m east of `b`, which faces it with device `w1` at `forward` m on its body
    /// axis: ahead of the body (+) the line of sight is clear, behind it (−) the body blocks it.
    fn link(forward: f64) -> Vec<UavSpec> {
        let a = UavSpec { master: Some(BodyVector::default()), ..hover("a", [10.0, 0.0, 0.0]) };
        let device = DeviceSpec {
            id: DeviceId::new("w1").unwrap(),
            peer: a.id.clone(),
            offset: BodyVector::new(forward, 0.0, 0.0),
            sectors: vec![],
        };
        vec![a, UavSpec { devices: vec![device], ..hover("b", [0.0, 0.0, 0.0]) }]
    }

    /// The single device of `uavs` and every report it delivers in `duration_s` s.
    fn reports(
        uavs: &[UavSpec],
        channel: &ChannelConfig,
        seed: u64,
        duration_s: f64,
    ) -> (WiWiDevice, Vec<WiWiSample>) {
        let world = World::of_uavs(uavs, &WindConfig::calm(), seed);
        let timebase = Timebase::new(1_735_689_600);
        let mut devices = WiWiDevice::of_uavs(uavs, channel, timebase, &world, seed, duration_s);
        assert_eq!(devices.len(), 1);
        let mut device = devices.remove(0);
        let mut samples = Vec::new();
        while let Some((_, record)) = device.next_record(&world) {
            let LogRecord::Wiwi(sample) = record else { panic!("a device emits wiwi records only") };
            samples.push(sample);
        }
        (device, samples)
    }

    /// A channel without phase noise, losses or clock errors.
    fn quiet(wavelength_m: f64) -> ChannelConfig {
        ChannelConfig {
            wavelength_m,
            phase_noise_rad: 0.0,
            shadow_phase_noise_rad: 0.0,
            loss_good: 0.0,
            loss_bad: 0.0,
            sensitivity_dbm: -130.0,
            timestamp_jitter_ns: 0.0,
            clock_offset_ns: 0.0,
            ground_reflection: false,
            ..ChannelConfig::default()
        }
    }

    fn loss_rate(samples: &[WiWiSample], slots: usize) -> f64 {
        1.0 - samples.len() as f64 / slots as f64
    }

    #[test]
    fn without_noise_the_phase_is_the_offset_minus_two_pi_range_over_lambda() {
        // Antenna at 0.3 m ahead of b's centre, master at 10 m: d = 9.7 m. With λ = 0.2 m,
        // 2π·d/λ = 97π, so φ = wrap(φ₀ − 97π) = wrap(φ₀ + π) in every report.
        let channel = quiet(0.2);
        let (device, samples) = reports(&link(0.3), &channel, 5, 10.0);
        assert_eq!(samples.len(), 200, "a lossless link delivers all 10 s × 20 Hz reports");
        let expected = wrap_phase(device.phase_offset_rad + PI);
        for s in &samples {
            assert!(
                wrap_phase(s.phase_rad - expected).abs() < 1e-9,
                "{} rad, not {expected} rad",
                s.phase_rad
            );
        }
        // 5 cm (λ/4) closer: 2π·9.65/0.2 = 96.5π, a quarter turn ahead. Same seed and ids,
        // same φ₀.
        let (_, closer) = reports(&link(0.35), &channel, 5, 10.0);
        let step = wrap_phase(closer[0].phase_rad - samples[0].phase_rad);
        assert!((step - PI / 2.0).abs() < 1e-9, "λ/4 closer moved the phase by {step} rad");
    }

    #[test]
    fn the_geometry_is_antenna_to_antenna_with_the_body_shadow_behind_it() {
        let uavs = link(-0.3);
        let world = World::of_uavs(&uavs, &WindConfig::calm(), 1);
        let device =
            WiWiDevice::of_uavs(&uavs, &ChannelConfig::default(), Timebase::new(0), &world, 1, 1.0).remove(0);
        let geometry = device.geometry(&world.state(1, 0.5), &world.state(0, 0.5));
        assert!((geometry.distance_m - 10.3).abs() < 1e-12, "{geometry:?}");
        assert!((geometry.attenuation_db - 20.0).abs() < 1e-12, "{geometry:?}");
    }

    #[test]
    fn losses_take_the_configured_share_in_bursts_of_the_configured_length() {
        // Every report lost in the bad state and none in the good one: the loss rate is the
        // bad share, 0.3, and a run of lost reports is a bad burst, mean 0.5 s × 20 Hz = 10.
        // 100 000 reports: the rate is known to about ±0.005 (1σ) and the mean run, from
        // ~3000 runs of σ ≈ 9.5, to about ±0.2.
        let channel = ChannelConfig {
            loss_good: 0.0,
            loss_bad: 1.0,
            bad_share_clear: 0.3,
            mean_burst_s: 0.5,
            sensitivity_dbm: -130.0,
            ..ChannelConfig::default()
        };
        assert_eq!(channel.expected_loss_rate(0.0), 0.3);
        let (_, samples) = reports(&link(0.3), &channel, 11, 5000.0);
        let measured = loss_rate(&samples, 100_000);
        assert!((measured - 0.3).abs() < 0.025, "loss rate {measured}");
        let gaps: Vec<u32> = samples.windows(2).map(|p| p[1].seq - p[0].seq - 1).filter(|&g| g > 0).collect();
        let mean_run = gaps.iter().map(|&g| f64::from(g)).sum::<f64>() / gaps.len() as f64;
        assert!((mean_run - 10.0).abs() < 1.0, "mean burst {mean_run} reports over {} bursts", gaps.len());
    }

    #[test]
    fn after_a_gap_that_breaks_the_lock_the_phase_jumps_and_only_then() {
        // A still link without phase noise: between two reports the phase moves only by a
        // jump. Bursts of losses (30 % of the time, 10 reports each on average) break the lock
        // when 5 or more reports in a row are lost.
        let bursty = ChannelConfig {
            loss_good: 0.0,
            loss_bad: 1.0,
            bad_share_clear: 0.3,
            phase_jump_after_lost: 5,
            phase_jump_probability: 1.0,
            ..quiet(0.326)
        };
        let (_, jumping) = reports(&link(0.3), &bursty, 12, 500.0);
        let steady = ChannelConfig { phase_jump_probability: 0.0, ..bursty.clone() };
        let (_, still) = reports(&link(0.3), &steady, 12, 500.0);
        let seqs = |samples: &[WiWiSample]| samples.iter().map(|s| s.seq).collect::<Vec<_>>();
        assert_eq!(seqs(&jumping), seqs(&still), "jumps change the phase, not which reports arrive");
        let (mut long_gaps, mut short_gaps) = (0, 0);
        for (pair, calm) in jumping.windows(2).zip(still.windows(2)) {
            let lost = pair[1].seq - pair[0].seq - 1;
            let jumped = wrap_phase(pair[1].phase_rad - pair[0].phase_rad).abs() > 1e-9;
            assert!(wrap_phase(calm[1].phase_rad - calm[0].phase_rad).abs() < 1e-9, "no jumps when off");
            if lost >= 5 {
                long_gaps += 1;
                assert!(jumped, "after {lost} lost reports (seq {}) the offset is new", pair[1].seq);
            } else {
                short_gaps += u32::from(lost > 0);
                assert!(!jumped, "after {lost} lost reports (seq {}) the lock held", pair[1].seq);
            }
        }
        assert!(long_gaps > 100 && short_gaps > 100, "{long_gaps} long and {short_gaps} short gaps");
    }

    #[test]
    fn a_shadowed_link_loses_more_than_a_clear_one() {
        // The defaults: a clear link is bad 15 % of the time, 0.15·0.95 + 0.85·0.02 = 0.1595
        // lost; behind the body (20 dB, full shadow) 0.85·0.95 + 0.15·0.02 = 0.8105 lost.
        let channel = ChannelConfig::default();
        let (_, clear) = reports(&link(0.3), &channel, 12, 5000.0);
        let (_, shadowed) = reports(&link(-0.3), &channel, 12, 5000.0);
        let (clear, shadowed) = (loss_rate(&clear, 100_000), loss_rate(&shadowed, 100_000));
        assert!((clear - 0.1595).abs() < 0.025, "clear link lost {clear}");
        assert!((shadowed - 0.8105).abs() < 0.025, "shadowed link lost {shadowed}");
    }

    #[test]
    fn the_body_and_the_sectors_shadow_by_direction() {
        let c = ChannelConfig::default(); // body radius 0.35 m, 20 dB, 5 cm soft edge; 3° sector edge
        let level = Quaternion::IDENTITY;
        let east = Enu::new(1.0, 0.0, 0.0);
        let shadow =
            |attitude: &Quaternion, forward: f64, left: f64, sectors: &[ShadowSector], toward: &Enu| {
                shadowing_db(&c, attitude, &BodyVector::new(forward, left, 0.0), sectors, toward)
            };
        // Master straight ahead: an antenna in front is clear, one behind the centre fully
        // blocked, one behind at the body radius to the side half blocked (the soft edge).
        assert_eq!(shadow(&level, 0.3, 0.0, &[], &east), 0.0);
        assert!((shadow(&level, -0.3, 0.0, &[], &east) - 20.0).abs() < 1e-12);
        assert!((shadow(&level, -0.3, 0.35, &[], &east) - 10.0).abs() < 1e-9);
        // The body frame turns with the UAV: facing north, the master to the north is ahead
        // (blocked for the rear antenna), the one to the south behind it (clear). A master to
        // the north-east is 45° off the body axis: the line passes the centre at
        // 0.3 m · sin 45° = 0.21 m, well inside the 0.35 m body, so it is blocked too.
        let north = Quaternion::from_yaw(PI / 2.0);
        assert!((shadow(&north, -0.3, 0.0, &[], &Enu::new(0.0, 1.0, 0.0)) - 20.0).abs() < 1e-9);
        assert_eq!(shadow(&north, -0.3, 0.0, &[], &Enu::new(0.0, -1.0, 0.0)), 0.0);
        assert!((shadow(&north, -0.3, 0.0, &[], &Enu::new(1.0, 1.0, 0.0)) - 20.0).abs() < 1e-9);
        // A 40° sector of 6 dB around forward: full inside, half at its 20° edge, none beyond.
        let arm = [ShadowSector { azimuth_deg: 0.0, width_deg: 40.0, depth_db: 6.0 }];
        let at = |deg: f64| Enu::new(deg.to_radians().cos(), deg.to_radians().sin(), 0.0);
        assert!((shadow(&level, 0.3, 0.0, &arm, &at(0.0)) - 6.0).abs() < 1e-12);
        assert!((shadow(&level, 0.3, 0.0, &arm, &at(20.0)) - 3.0).abs() < 1e-9);
        assert!((shadow(&level, 0.3, 0.0, &arm, &at(-20.0)) - 3.0).abs() < 1e-9);
        assert_eq!(shadow(&level, 0.3, 0.0, &arm, &at(90.0)), 0.0);
    }
}
