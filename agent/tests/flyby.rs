//! Synthetic straight fly-bys in the paper's geometry: the paper baseline, the fusion and the
//! RTK baseline predict the same pass from the same samples; the fusion must do better than
//! the paper. Run with `--nocapture` to see the errors in ms.

use std::f64::consts::TAU;

use ultraspot_agent::estimation::{PassEstimator, PassSetup, Prediction, RangeLock, Scenario};
use ultraspot_protocol::{CommonTime, Enu, EstimateMethod, FixKind, Pose, Quaternion, UavId, WiWiSample};

const PERIOD_NS: i64 = 50_000_000;
const LOCK_NS: i64 = 1_000_000_000_000;

/// splitmix64: reproducible randomness without a dependency.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gaussian(&mut self) -> f64 {
        (-2.0 * (1.0 - self.uniform()).ln()).sqrt() * (TAU * self.uniform()).cos()
    }
}

/// The link of one device: a two-state (Gilbert–Elliott) burst-loss channel.
#[derive(Clone, Copy)]
struct Channel {
    shadowed: bool,
}

#[derive(Clone, Copy)]
struct Impairments {
    phase_noise_rad: f64,
    /// Probability per sample of entering / leaving a shadow burst, and the loss inside it.
    burst_start: f64,
    burst_end: f64,
    loss_in_burst: f64,
    loss_outside: f64,
}

const CLEAN: Impairments = Impairments {
    phase_noise_rad: 0.0,
    burst_start: 0.0,
    burst_end: 1.0,
    loss_in_burst: 0.0,
    loss_outside: 0.0,
};

/// σ = 0.05 rad (2.6 mm of range), bursts averaging 1 s, 90 % loss inside, 10 % outside.
const ROUGH: Impairments = Impairments {
    phase_noise_rad: 0.05,
    burst_start: 0.02,
    burst_end: 0.05,
    loss_in_burst: 0.9,
    loss_outside: 0.1,
};

struct Pass {
    setup: PassSetup,
    /// Visitor body-centre speed, m/s (the owner flies at the same speed in scenario 2).
    speed_mps: f64,
    truth_entry: CommonTime,
    truth_exit: CommonTime,
}

impl Pass {
    fn paper(scenario: Scenario, speed_mps: f64) -> Pass {
        let (owner, visitor) = (UavId::new("uav-a").unwrap(), UavId::new("uav-b").unwrap());
        let lock = RangeLock {
            time: CommonTime::from_nanos(LOCK_NS),
            distance_m: 50.5,
            rate_mps: 0.0,
            fix: ultraspot_protocol::FixKind::Rtk,
        };
        let setup = PassSetup::paper(owner, visitor, scenario, lock).unwrap();
        let closing_mps = speed_mps * scenario.closing_factor();
        let along_at_lock = (50.5f64.powi(2) - 50.0).sqrt();
        let at = |gap_m: f64| CommonTime::from_nanos(LOCK_NS) + (gap_m / closing_mps * 1e9) as i64;
        let g = setup.geometry;
        Pass {
            truth_entry: at(along_at_lock + g.entry_along_m),
            truth_exit: at(along_at_lock + g.exit_along_m),
            setup,
            speed_mps,
        }
    }

    /// Visitor flies east, the owner is r to its north and h above: positions at `t`, ENU m.
    fn positions(&self, t: CommonTime) -> (Enu, Enu) {
        let secs = t.secs_since(CommonTime::from_nanos(LOCK_NS));
        let along_at_lock = (50.5f64.powi(2) - 50.0).sqrt();
        let g = self.setup.geometry;
        let visitor =
            Enu::new(-along_at_lock + self.speed_mps * secs, -g.lateral_offset_m, -g.height_offset_m);
        let owner_speed = self.speed_mps * (self.setup.scenario.closing_factor() - 1.0);
        (visitor, Enu::new(-owner_speed * secs, 0.0, 0.0))
    }

    fn velocities(&self) -> (Enu, Enu) {
        let owner_speed = self.speed_mps * (self.setup.scenario.closing_factor() - 1.0);
        (Enu::new(self.speed_mps, 0.0, 0.0), Enu::new(-owner_speed, 0.0, 0.0))
    }

    fn pose(&self, uav: &UavId, time: CommonTime, position: Enu, velocity: Enu) -> Pose {
        Pose {
            uav: uav.clone(),
            time,
            position,
            orientation: Quaternion::IDENTITY,
            velocity,
            fix: FixKind::Rtk,
        }
    }

    /// Feeds 20 Hz Wi-Wi of every device (and 10 Hz RTK poses of both UAVs if `poses`) from the
    /// lock until `until`, then asks for a prediction.
    fn run(
        &self,
        estimator: &mut dyn PassEstimator,
        until: CommonTime,
        impairments: Impairments,
        poses: bool,
    ) -> Option<Prediction> {
        let mut rng = Rng(7);
        let mut channels = vec![Channel { shadowed: false }; self.setup.devices.len()];
        let (v_visitor, v_owner) = self.velocities();
        let lambda = self.setup.lambda_m;
        for tick in 0.. {
            let time = CommonTime::from_nanos(LOCK_NS + tick * PERIOD_NS);
            if time > until {
                break;
            }
            let (visitor, owner) = self.positions(time);
            if poses && tick % 2 == 0 {
                let noisy = |p: Enu, rng: &mut Rng| {
                    p.add(&Enu::new(rng.gaussian(), rng.gaussian(), rng.gaussian()).scale(0.02))
                };
                for (uav, position, velocity) in
                    [(&self.setup.owner, owner, v_owner), (&self.setup.visitor, visitor, v_visitor)]
                {
                    let pose = self.pose(uav, time, noisy(position, &mut rng), velocity);
                    estimator.on_pose(&pose).unwrap();
                }
            }
            for (i, mount) in self.setup.devices.iter().enumerate() {
                let channel = &mut channels[i];
                let flip = if channel.shadowed { impairments.burst_end } else { impairments.burst_start };
                channel.shadowed ^= rng.uniform() < flip;
                let loss =
                    if channel.shadowed { impairments.loss_in_burst } else { impairments.loss_outside };
                let noise = rng.gaussian() * impairments.phase_noise_rad;
                if rng.uniform() < loss {
                    continue;
                }
                let antenna = visitor.add(&Quaternion::IDENTITY.rotate(&mount.offset));
                let range = antenna.distance(&owner);
                let phase = (0.3 * i as f64 - TAU * range / lambda + noise).rem_euclid(TAU);
                let sample = WiWiSample {
                    uav: self.setup.visitor.clone(),
                    device: mount.device.clone(),
                    peer: self.setup.owner.clone(),
                    seq: tick as u32,
                    time,
                    phase_rad: if phase > std::f64::consts::PI { phase - TAU } else { phase },
                    rssi_dbm: -60.0,
                };
                estimator.on_wiwi(&sample).unwrap();
            }
        }
        estimator.predict(until)
    }

    /// |entry error|, |exit error| in ms.
    fn errors_ms(&self, p: &Prediction) -> (f64, f64) {
        let ms = |a: CommonTime, b: CommonTime| a.nanos_since(b).abs() as f64 / 1e6;
        (ms(p.entry_time, self.truth_entry), ms(p.exit_time, self.truth_exit))
    }
}

/// |entry error|, |exit error| in ms; `None` when the estimator gave no prediction.
type Errors = Option<(f64, f64)>;

/// Runs the paper, fusion and RTK estimators on one pass, predicting 3 s before the entry.
fn compare(name: &str, pass: &Pass, impairments: Impairments, fusion_uses_pose: bool) -> [Errors; 3] {
    let until = pass.truth_entry - 3_000_000_000;
    let paper_method = match pass.setup.scenario {
        Scenario::OwnerHovering => EstimateMethod::PaperHovering,
        Scenario::CounterDirectional => EstimateMethod::PaperCounterDirectional,
    };
    [(paper_method, false), (EstimateMethod::Fusion, fusion_uses_pose), (EstimateMethod::Rtk, true)].map(
        |(method, poses)| {
            let mut estimator = pass.setup.build(method, &Default::default()).unwrap();
            let prediction = pass.run(estimator.as_mut(), until, impairments, poses);
            match &prediction {
                Some(p) => {
                    let (entry, exit) = pass.errors_ms(p);
                    println!(
                        "{name:<42} {method:<24?} entry error {entry:8.1} ms  exit error {exit:8.1} ms  \
                         σ(entry) {:6.1} ms",
                        p.entry_sigma_ns as f64 / 1e6
                    );
                }
                None => println!("{name:<42} {method:<24?} no prediction"),
            }
            prediction.map(|p| pass.errors_ms(&p))
        },
    )
}

/// The fusion predicted, and better than the paper did (or the paper could not predict).
#[track_caller]
fn assert_fusion_beats_paper(paper: Errors, fusion: Errors, fusion_bound_ms: f64) {
    let (entry, exit) = fusion.expect("fusion must predict");
    if let Some((paper_entry, paper_exit)) = paper {
        assert!(entry < paper_entry && exit < paper_exit, "paper {paper:?} fusion {fusion:?}");
    }
    assert!(entry < fusion_bound_ms && exit < fusion_bound_ms, "fusion {fusion:?}");
}

#[test]
fn hovering_flyby_noise_free_fusion_beats_the_paper() {
    let pass = Pass::paper(Scenario::OwnerHovering, 1.0);
    let [paper, fusion, _] = compare("scenario 1, 1 m/s, noise-free", &pass, CLEAN, false);
    // The paper applies the body-centre d0 to an antenna 0.3 m off it; the fusion models it.
    assert!(paper.is_some(), "noise-free, the paper predicts");
    assert_fusion_beats_paper(paper, fusion, 20.0);
}

#[test]
fn hovering_flyby_with_phase_noise_and_bursty_loss_fusion_beats_the_paper() {
    let pass = Pass::paper(Scenario::OwnerHovering, 1.0);
    let [paper, fusion, _] = compare("scenario 1, 1 m/s, noise + bursty loss", &pass, ROUGH, false);
    assert_fusion_beats_paper(paper, fusion, 50.0);
}

#[test]
fn counter_directional_flyby_at_2_m_s_each_needs_the_pose_and_fusion_has_it() {
    // 4 m/s of closing speed aliases the paper's continuity unwrapping (limit 3.26 m/s).
    let pass = Pass::paper(Scenario::CounterDirectional, 2.0);
    let [paper, fusion, _] = compare("scenario 2, 2+2 m/s, noise + bursty loss", &pass, ROUGH, true);
    assert_fusion_beats_paper(paper, fusion, 50.0);
}
