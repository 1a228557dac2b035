//! Guidance for the visitor's autopilot, sans I/O: the paper's pose and approach costs turned
//! into a heading correction and an approach speed (paper §II, System Models 1 and 2).
//!
//! - Heading (J1, the relative-pose cost): the RSSI footprint of the four Wi-Wi devices against
//!   its calibrated reference ([`FootprintReference::heading_correction_rad`]), clamped to
//!   `max_heading_correction_rad`.
//! - Speed (J2, reach d_safe without overshoot, and the schedule): [`approach_speed`].
//!
//! [`GuidanceCore`] is fed estimates, committed windows, the own pose and Wi-Wi samples, and
//! hands out one [`Guidance`] per period from [`GuidanceCore::poll_guidance`] while the
//! freshest estimate is younger than `stale_after_ns`. When estimates stop, guidance stops:
//! an autopilot in offboard or guided mode then falls back on its own failsafe, which is
//! safer than flying on a prediction nobody refreshes.

use std::collections::{BTreeMap, VecDeque};

use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{
    BodyVector, CommonTime, DeviceId, Estimate, Guidance, Pose, ScheduleStep, SpotRef, UavId, WiWiSample,
    Window,
};

use ultraspot_estimation::rssi::FootprintReference;

/// The guidance law's limits; distances in m, speeds in m/s.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidanceLimits {
    /// Closest the visitor may come to the owner (the paper's d_safe ≈ 4 m).
    pub d_safe_m: f64,
    /// Deceleration the airframe can be relied on for, m/s²: the closing speed at distance d
    /// stays within √(2·a·(d − d_safe)), so the visitor can always stop at d_safe.
    pub max_decel_m_s2: f64,
    /// Fastest approach speed ever asked for.
    pub max_speed_m_s: f64,
    /// Largest heading correction in one guidance, rad.
    pub max_heading_correction_rad: f64,
}

impl Default for GuidanceLimits {
    fn default() -> Self {
        Self { d_safe_m: 4.0, max_decel_m_s2: 1.0, max_speed_m_s: 3.0, max_heading_correction_rad: 0.17 }
    }
}

/// The state of one approach, as plain values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    pub now: CommonTime,
    /// Distance to the owner, m.
    pub distance_m: f64,
    /// Rate at which that distance shrinks, m/s (negative when opening).
    pub closing_speed_m_s: f64,
    /// Current ground speed, m/s.
    pub ground_speed_m_s: f64,
    /// Predicted spot entry at the current speed.
    pub entry_time: CommonTime,
    /// Committed switch-on of the spot's window, if any.
    pub switch_on: Option<CommonTime>,
}

/// The speed to fly and whether to abort.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachCommand {
    pub speed_m_s: f64,
    pub abort: bool,
}

/// The approach speed: the ground speed scaled so that the predicted entry moves onto the
/// committed switch-on, `v · (t_entry − now) / (t_on − now)`; then scaled down until the
/// closing speed is within the braking bound √(2·a·(d − d_safe)); then clamped to
/// [0, max_speed]. At or inside d_safe the command is an abort at zero speed.
pub fn approach_speed(limits: &GuidanceLimits, a: &Approach) -> ApproachCommand {
    let margin_m = a.distance_m - limits.d_safe_m;
    if margin_m <= 0.0 {
        return ApproachCommand { speed_m_s: 0.0, abort: true };
    }
    let mut speed = a.ground_speed_m_s;
    if let Some(on) = a.switch_on {
        let (to_entry, to_on) = (a.entry_time.nanos_since(a.now), on.nanos_since(a.now));
        if to_entry > 0 && to_on > 0 {
            speed *= to_entry as f64 / to_on as f64;
        }
    }
    let braking_bound = (2.0 * limits.max_decel_m_s2 * margin_m).sqrt();
    let closing = a.closing_speed_m_s * speed / a.ground_speed_m_s.max(f64::MIN_POSITIVE);
    if closing > braking_bound {
        speed *= braking_bound / closing;
    }
    ApproachCommand { speed_m_s: speed.clamp(0.0, limits.max_speed_m_s), abort: false }
}

/// How the core runs.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidanceConfig {
    pub limits: GuidanceLimits,
    /// Between two guidance messages, ns.
    pub period_ns: i64,
    /// Guidance stops when the newest estimate is older than this, ns.
    pub stale_after_ns: i64,
    /// The reference footprint: each device's RSSI, dBm, in the calibrated pose (paper: at
    /// 4.24 m), with its mount. Empty: no heading correction.
    pub footprint: Vec<(DeviceId, BodyVector, f64)>,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            limits: GuidanceLimits::default(),
            period_ns: 100 * NANOS_PER_MILLI,
            stale_after_ns: 500 * NANOS_PER_MILLI,
            footprint: Vec::new(),
        }
    }
}

/// The closing speed is measured over at least this span of estimates, ns: Wi-Wi estimates
/// arrive at 20 Hz and one interval's distance step is mostly noise.
const CLOSING_SPAN_NS: i64 = 500 * NANOS_PER_MILLI;

/// A Wi-Wi RSSI older than this does not enter the footprint, ns.
const RSSI_MAX_AGE_NS: i64 = 1_000 * NANOS_PER_MILLI;

/// The guidance of one visitor.
pub struct GuidanceCore {
    me: UavId,
    config: GuidanceConfig,
    reference: Option<FootprintReference>,
    /// Latest RSSI, dBm, and its time, per footprint device.
    rssi: Vec<Option<(CommonTime, f64)>>,
    /// Recent (time, distance) of each spot's estimates, and the latest estimate.
    passes: BTreeMap<SpotRef, (Estimate, VecDeque<(CommonTime, f64)>)>,
    /// Committed switch-on per spot, with the step it belongs to.
    windows: BTreeMap<SpotRef, (ScheduleStep, CommonTime)>,
    ground_speed_m_s: f64,
    next_due: CommonTime,
}

impl GuidanceCore {
    pub fn new(me: UavId, config: GuidanceConfig) -> GuidanceCore {
        let reference = (!config.footprint.is_empty()).then(|| {
            let rssi: Vec<f64> = config.footprint.iter().map(|(_, _, r)| *r).collect();
            let mounts: Vec<BodyVector> = config.footprint.iter().map(|(_, m, _)| *m).collect();
            FootprintReference::calibrate(&rssi, &mounts)
        });
        let rssi = vec![None; config.footprint.len()];
        GuidanceCore {
            me,
            config,
            reference,
            rssi,
            passes: BTreeMap::new(),
            windows: BTreeMap::new(),
            ground_speed_m_s: 0.0,
            next_due: CommonTime(i64::MIN),
        }
    }

    pub fn handle_estimate(&mut self, estimate: &Estimate) {
        let (latest, history) =
            self.passes.entry(estimate.spot.clone()).or_insert_with(|| (estimate.clone(), VecDeque::new()));
        *latest = estimate.clone();
        history.push_back((estimate.time, estimate.distance_m));
        // Keep one point older than the span, so the span is always covered.
        while history.len() > 2 && history[1].0.nanos_since(estimate.time) <= -CLOSING_SPAN_NS {
            history.pop_front();
        }
    }

    /// A window armed by the coordinator; only this visitor's own windows steer it.
    pub fn handle_window(&mut self, window: &Window) {
        if window.visitor == self.me {
            self.windows.insert(window.spot.clone(), (window.step(), window.on_time));
        }
    }

    /// A cancelled step (revised or aborted) no longer sets the schedule.
    pub fn handle_cancel(&mut self, step: &ScheduleStep) {
        self.windows.retain(|_, (armed, _)| !(armed.schedule == step.schedule && armed.epoch <= step.epoch));
    }

    pub fn handle_pose(&mut self, pose: &Pose) {
        self.ground_speed_m_s = pose.velocity.east.hypot(pose.velocity.north);
    }

    pub fn handle_wiwi(&mut self, sample: &WiWiSample) {
        if let Some(i) = self.config.footprint.iter().position(|(d, _, _)| d == &sample.device) {
            self.rssi[i] = Some((sample.time, sample.rssi_dbm));
        }
    }

    /// When [`GuidanceCore::poll_guidance`] has something to say next, if it will.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<CommonTime> {
        // Once the newest estimate goes stale nothing more is due until the next one arrives:
        // a deadline in the past would have the driver wake at once, for ever.
        self.freshest().and_then(|(estimate, _)| {
            let next = self.next_due.max(estimate.time);
            (next.nanos_since(estimate.time) <= self.config.stale_after_ns).then_some(next)
        })
    }

    /// The guidance due at `now`: at most one per period, and none once the newest estimate is
    /// older than `stale_after_ns`.
    #[must_use]
    pub fn poll_guidance(&mut self, now: CommonTime) -> Option<Guidance> {
        if now < self.next_due {
            return None;
        }
        let (estimate, history) =
            self.freshest().filter(|(e, _)| now.nanos_since(e.time) <= self.config.stale_after_ns)?;
        let closing_speed_m_s = match (history.front(), history.back()) {
            (Some(&(t0, d0)), Some(&(t1, d1))) if t1.nanos_since(t0) >= CLOSING_SPAN_NS => {
                (d0 - d1) / t1.secs_since(t0)
            }
            _ => 0.0,
        };
        let approach = Approach {
            now,
            distance_m: estimate.distance_m,
            closing_speed_m_s,
            ground_speed_m_s: self.ground_speed_m_s,
            entry_time: estimate.entry_time,
            switch_on: self.windows.get(&estimate.spot).map(|(_, on)| *on),
        };
        let command = approach_speed(&self.config.limits, &approach);
        let guidance = Guidance {
            uav: self.me.clone(),
            spot: estimate.spot.clone(),
            time: now,
            heading_correction_rad: self.heading_correction(now),
            approach_speed_m_s: command.speed_m_s,
            distance_m: estimate.distance_m.max(0.0),
            abort: command.abort,
        };
        self.next_due = now.saturating_add_nanos(self.config.period_ns);
        Some(guidance)
    }

    /// The spot whose estimate is newest, with its distance history.
    fn freshest(&self) -> Option<(&Estimate, &VecDeque<(CommonTime, f64)>)> {
        self.passes.values().max_by_key(|(e, _)| e.time).map(|(e, h)| (e, h))
    }

    /// The footprint's correction, clamped; 0 without a reference or a recent RSSI of every
    /// footprint device.
    fn heading_correction(&self, now: CommonTime) -> f64 {
        let Some(reference) = &self.reference else { return 0.0 };
        let rssi: Option<Vec<f64>> = self
            .rssi
            .iter()
            .map(|r| r.filter(|(t, _)| now.nanos_since(*t) <= RSSI_MAX_AGE_NS).map(|(_, v)| v))
            .collect();
        let limit = self.config.limits.max_heading_correction_rad;
        rssi.and_then(|r| reference.heading_correction_rad(&r)).map_or(0.0, |c| c.clamp(-limit, limit))
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::{EstimateMethod, SpotId};

    use super::*;

    const MS: i64 = NANOS_PER_MILLI;
    const T0: i64 = 1_767_225_600_000_000_000;

    fn at_ms(ms: i64) -> CommonTime {
        CommonTime(T0 + ms * MS)
    }

    fn approach(distance_m: f64, closing: f64, ground: f64) -> Approach {
        Approach {
            now: at_ms(0),
            distance_m,
            closing_speed_m_s: closing,
            ground_speed_m_s: ground,
            entry_time: at_ms(10_000),
            switch_on: None,
        }
    }

    #[test]
    fn approaching_too_fast_gives_the_braking_speed() {
        // 2 m beyond d_safe with 1 m/s² of braking: closing at most √(2·1·2) = 2 m/s. Closing
        // at 3 m/s head-on, the speed drops to 2 m/s.
        let c = approach_speed(&GuidanceLimits::default(), &approach(6.0, 3.0, 3.0));
        assert_eq!(c, ApproachCommand { speed_m_s: 2.0, abort: false });
        // A fly-by closes at half its ground speed: 4 m/s ground is 2 m/s closing, allowed.
        let flyby = approach_speed(
            &GuidanceLimits { max_speed_m_s: 5.0, ..GuidanceLimits::default() },
            &approach(6.0, 2.0, 4.0),
        );
        assert_eq!(flyby.speed_m_s, 4.0);
    }

    #[test]
    fn the_speed_moves_the_entry_onto_the_committed_switch_on() {
        // At 1 m/s the spot is 10 s away, the window opens in 12.5 s: 10/12.5 = 0.8 m/s.
        let a = Approach { switch_on: Some(at_ms(12_500)), ..approach(40.0, 0.5, 1.0) };
        assert_eq!(approach_speed(&GuidanceLimits::default(), &a).speed_m_s, 0.8);
    }

    #[test]
    fn inside_the_safe_distance_is_an_abort_and_speeds_are_clamped() {
        let limits = GuidanceLimits::default();
        assert_eq!(
            approach_speed(&limits, &approach(3.9, 0.0, 1.0)),
            ApproachCommand { speed_m_s: 0.0, abort: true }
        );
        // Far out and late for the window: 2 m/s × 10/4 = 5 m/s, clamped to 3 m/s.
        let a = Approach { switch_on: Some(at_ms(4_000)), ..approach(50.0, 0.1, 2.0) };
        assert_eq!(approach_speed(&limits, &a).speed_m_s, 3.0);
    }

    fn id<T>(make: fn(String) -> Result<T, ultraspot_protocol::IdError>, s: &str) -> T {
        make(s.to_owned()).unwrap_or_else(|e| panic!("{e}"))
    }

    fn spot() -> SpotRef {
        SpotRef { owner: id(UavId::new, "a"), spot: id(SpotId::new, "s1") }
    }

    fn estimate(ms: i64, distance_m: f64) -> Estimate {
        Estimate {
            uav: id(UavId::new, "b"),
            spot: spot(),
            method: EstimateMethod::Fusion,
            time: at_ms(ms),
            entry_time: at_ms(ms + 10_000),
            exit_time: at_ms(ms + 12_000),
            entry_sigma_ns: 50 * MS,
            exit_sigma_ns: 50 * MS,
            distance_m,
        }
    }

    const MOUNTS: [(f64, f64); 4] = [(0.3, 0.3), (0.3, -0.3), (-0.3, -0.3), (-0.3, 0.3)];

    fn footprint_config() -> GuidanceConfig {
        let devices = ["fl", "fr", "rr", "rl"];
        let reference = [-50.0, -60.0, -65.0, -55.0];
        GuidanceConfig {
            footprint: (0..4)
                .map(|i| {
                    (
                        id(DeviceId::new, devices[i]),
                        BodyVector::new(MOUNTS[i].0, MOUNTS[i].1, 0.0),
                        reference[i],
                    )
                })
                .collect(),
            ..GuidanceConfig::default()
        }
    }

    fn rssi(core: &mut GuidanceCore, ms: i64, values: [f64; 4]) {
        for (device, rssi_dbm) in ["fl", "fr", "rr", "rl"].into_iter().zip(values) {
            core.handle_wiwi(&WiWiSample {
                uav: id(UavId::new, "b"),
                device: id(DeviceId::new, device),
                peer: id(UavId::new, "a"),
                seq: 0,
                time: at_ms(ms),
                phase_rad: 0.0,
                rssi_dbm,
            });
        }
    }

    #[test]
    fn a_deviating_footprint_turns_toward_the_reference_within_the_limit() {
        let mut core = GuidanceCore::new(id(UavId::new, "b"), footprint_config());
        core.handle_estimate(&estimate(0, 20.0));
        rssi(&mut core, 0, [-51.0, -61.0, -66.0, -56.0]);
        assert_eq!(core.poll_guidance(at_ms(0)).map(|g| g.heading_correction_rad), Some(0.0), "same ranking");
        // The owner drifted to the rear left (+53° needed, see rssi.rs): the 0.17 rad limit.
        rssi(&mut core, 100, [-55.0, -65.0, -60.0, -50.0]);
        assert_eq!(core.poll_guidance(at_ms(100)).map(|g| g.heading_correction_rad), Some(0.17));
    }

    #[test]
    fn guidance_comes_once_per_period_and_stops_when_the_estimate_goes_stale() {
        let mut core = GuidanceCore::new(id(UavId::new, "b"), GuidanceConfig::default());
        assert_eq!(core.poll_timeout(), None);
        core.handle_estimate(&estimate(0, 30.0));
        assert!(core.poll_guidance(at_ms(0)).is_some());
        assert_eq!(core.poll_guidance(at_ms(50)), None, "within the 100 ms period");
        assert_eq!(core.poll_timeout(), Some(at_ms(100)));
        assert!(core.poll_guidance(at_ms(100)).is_some());
        assert!(core.poll_guidance(at_ms(500)).is_some(), "500 ms old is still fresh");
        assert_eq!(core.poll_timeout(), None, "the next period would be stale: nothing is due");
        assert_eq!(core.poll_guidance(at_ms(600)), None, "601 ms old is stale");
        core.handle_estimate(&estimate(700, 30.0));
        assert_eq!(core.poll_timeout(), Some(at_ms(700)), "a fresh estimate is due at once");
    }

    #[test]
    fn the_closing_speed_comes_from_half_a_second_of_estimates() {
        let mut core = GuidanceCore::new(id(UavId::new, "b"), GuidanceConfig::default());
        core.handle_pose(&Pose {
            uav: id(UavId::new, "b"),
            time: at_ms(0),
            position: ultraspot_protocol::Enu::ZERO,
            orientation: ultraspot_protocol::Quaternion::IDENTITY,
            velocity: ultraspot_protocol::Enu::new(3.0, 0.0, 0.0),
            fix: ultraspot_protocol::FixKind::Rtk,
        });
        // Closing 3 m/s head-on at 6 m: 6 → 4.5 m in 0.5 s. Braking bound √(2·1·2) = 2 m/s.
        for (ms, d) in [(0, 7.5), (250, 6.75), (500, 6.0)] {
            core.handle_estimate(&estimate(ms, d));
        }
        let g = core.poll_guidance(at_ms(500)).expect("fresh");
        assert!((g.approach_speed_m_s - 2.0).abs() < 1e-9, "{g:?}");
    }

    #[test]
    fn a_cancelled_window_no_longer_sets_the_speed() {
        let mut core = GuidanceCore::new(id(UavId::new, "b"), GuidanceConfig::default());
        let window = Window {
            schedule: id(ultraspot_protocol::ScheduleId::new, "s1-1"),
            visitor: id(UavId::new, "b"),
            spot: spot(),
            epoch: 1,
            on_time: at_ms(12_500),
            off_time: at_ms(14_000),
            guard_ns: 100 * MS,
            commit_deadline: at_ms(5_000),
        };
        core.handle_pose(&Pose {
            uav: id(UavId::new, "b"),
            time: at_ms(0),
            position: ultraspot_protocol::Enu::ZERO,
            orientation: ultraspot_protocol::Quaternion::IDENTITY,
            velocity: ultraspot_protocol::Enu::new(1.0, 0.0, 0.0),
            fix: ultraspot_protocol::FixKind::Rtk,
        });
        core.handle_window(&window);
        core.handle_estimate(&estimate(0, 40.0));
        assert_eq!(core.poll_guidance(at_ms(0)).map(|g| g.approach_speed_m_s), Some(0.8));
        core.handle_cancel(&window.step());
        assert_eq!(core.poll_guidance(at_ms(100)).map(|g| g.approach_speed_m_s), Some(1.0));
    }
}
