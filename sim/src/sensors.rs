//! Position sensors for the baselines: GNSS and RTK-GNSS fixes, and the navigation pose.
//!
//! A fix error is a slow bias (a smooth random process, the multipath and atmosphere part
//! that makes GNSS wander by metres) plus white noise per fix. The pose a UAV publishes is its
//! autopilot's RTK-aided solution: the RTK error process of the same UAV (so pose and RTK
//! fixes agree as they would on a real UAV), the attitude with slowly varying errors of tilt
//! and heading, and a noisy velocity.
//! In an RTK outage ([`RtkOutage`]) the RTK receiver is silent and the pose is the plain GNSS
//! solution: the GNSS receiver's error process, `fix = gnss`.

use nalgebra::UnitQuaternion;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use ultraspot_protocol::log::{GnssFix, LogRecord};
use ultraspot_protocol::{CommonTime, Enu, FixKind, Geodetic, Pose, Quaternion, UavId};

pub use crate::config::{FixNoise, RtkOutage, SensorsConfig};
use crate::noise::{SpectralProcess, gaussian, stream};
use crate::scenario::Timebase;
use crate::source::Source;
use crate::world::World;

/// The position error of one UAV's receiver of one kind, a pure function of time plus a
/// white-noise stream.
struct FixError {
    bias: [SpectralProcess; 3],
    noise: [f64; 3],
    rng: ChaCha8Rng,
}

impl FixError {
    /// `receiver` names the receiver in stream keys (`"gnss"`, `"rtk"`).
    fn new(noise: &FixNoise, seed: u64, uav: &UavId, receiver: &str, purpose: &str) -> FixError {
        // The bias depends on (uav, receiver) only, so the pose and the RTK fixes share it.
        let mut bias_rng = stream(seed, uav.as_str(), &format!("{receiver}-bias"));
        let mut axis = |rms| SpectralProcess::new(&mut bias_rng, rms, noise.bias_time_s, 1.0, 16);
        let bias =
            [axis(noise.horizontal_bias_m), axis(noise.horizontal_bias_m), axis(noise.vertical_bias_m)];
        FixError {
            bias,
            noise: [noise.horizontal_noise_m, noise.horizontal_noise_m, noise.vertical_noise_m],
            rng: stream(seed, uav.as_str(), &format!("{receiver}-{purpose}")),
        }
    }

    /// Error at `t_s` (s), m, ENU.
    fn sample(&mut self, t_s: f64) -> Enu {
        let [e, n, u] =
            [0, 1, 2].map(|i| self.bias[i].eval(t_s)[0] + gaussian(&mut self.rng) * self.noise[i]);
        Enu::new(e, n, u)
    }
}

/// Ticks of a fixed-rate sensor: the k-th record is at `phase_s + k / rate_hz`.
struct Ticks {
    rate_hz: f64,
    /// s.
    phase_s: f64,
    next: u64,
    /// s.
    end_s: f64,
}

impl Ticks {
    fn new(rate_hz: f64, rng: &mut impl Rng, end_s: f64) -> Ticks {
        // A random phase, so that sensors of different UAVs do not tick in lockstep.
        Ticks { rate_hz, phase_s: rng.random::<f64>() / rate_hz, next: 0, end_s }
    }

    fn next(&mut self) -> Option<f64> {
        let t = self.phase_s + self.next as f64 / self.rate_hz;
        self.next += 1;
        (t < self.end_s).then_some(t)
    }
}

/// The `gnss` records of one UAV from one receiver.
pub struct FixSource {
    /// The UAV that carries the receiver.
    pub uav: UavId,
    index: usize,
    kind: FixKind,
    ticks: Ticks,
    error: FixError,
    origin: Geodetic,
    timebase: Timebase,
    /// When this receiver has no fix (RTK outages of its UAV).
    outages: Vec<RtkOutage>,
}

/// The `pose` records of one UAV.
pub struct PoseSource {
    /// The UAV whose navigation pose this is.
    pub uav: UavId,
    index: usize,
    ticks: Ticks,
    error: FixError,
    /// The plain GNSS solution's error, for the RTK outages of this UAV.
    gnss_error: FixError,
    outages: Vec<RtkOutage>,
    velocity_noise_m_s: f64,
    /// The slow velocity error of a plain GNSS pose, east, north, up, m/s.
    gnss_velocity_bias: [SpectralProcess; 3],
    /// The attitude's errors about the body's forward, left and up axes, rad.
    attitude_error: [SpectralProcess; 3],
    timebase: Timebase,
}

impl FixSource {
    /// The GNSS and RTK receivers of every UAV of `world` (those with a rate above 0), fixes
    /// until `end_s` s given as geodetic points about `origin`.
    pub fn all(
        sensors: &SensorsConfig,
        origin: Geodetic,
        timebase: Timebase,
        world: &World,
        seed: u64,
        end_s: f64,
    ) -> Vec<FixSource> {
        let mut sources = Vec::new();
        for (index, uav) in world.uavs.iter().enumerate() {
            let receivers = [(FixKind::Gnss, "gnss", &sensors.gnss), (FixKind::Rtk, "rtk", &sensors.rtk)];
            for (kind, receiver, noise) in receivers {
                if noise.rate_hz <= 0.0 {
                    continue;
                }
                let error = FixError::new(noise, seed, &uav.id, receiver, "fix");
                let outages = if kind == FixKind::Rtk { outages_of(sensors, &uav.id) } else { Vec::new() };
                let mut tick_rng = stream(seed, uav.id.as_str(), &format!("{receiver}-ticks"));
                sources.push(FixSource {
                    uav: uav.id.clone(),
                    index,
                    kind,
                    ticks: Ticks::new(noise.rate_hz, &mut tick_rng, end_s),
                    error,
                    origin,
                    timebase,
                    outages,
                });
            }
        }
        sources
    }
}

/// The outages that hit `uav`.
fn outages_of(sensors: &SensorsConfig, uav: &UavId) -> Vec<RtkOutage> {
    sensors.rtk_outages.iter().filter(|o| o.hits(uav)).cloned().collect()
}

impl Source for FixSource {
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)> {
        let mut t_s = self.ticks.next()?;
        while self.outages.iter().any(|o| o.spans(t_s)) {
            t_s = self.ticks.next()?;
        }
        let measured = world.state(self.index, t_s).position.add(&self.error.sample(t_s));
        let g = Geodetic::from_enu(&measured, &self.origin);
        let time = self.timebase.time(t_s);
        Some((
            time,
            LogRecord::Gnss(GnssFix {
                uav: self.uav.clone(),
                time,
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                alt_m: g.alt_m,
                fix: self.kind,
            }),
        ))
    }
}

impl PoseSource {
    /// The navigation pose of every UAV of `world` until `end_s` s.
    pub fn all(
        sensors: &SensorsConfig,
        timebase: Timebase,
        world: &World,
        seed: u64,
        end_s: f64,
    ) -> Vec<PoseSource> {
        world
            .uavs
            .iter()
            .enumerate()
            .map(|(index, uav)| PoseSource {
                uav: uav.id.clone(),
                index,
                ticks: Ticks::new(
                    sensors.pose_rate_hz,
                    &mut stream(seed, uav.id.as_str(), "pose-ticks"),
                    end_s,
                ),
                error: FixError::new(&sensors.rtk, seed, &uav.id, "rtk", "pose"),
                gnss_error: FixError::new(&sensors.gnss, seed, &uav.id, "gnss", "pose"),
                outages: outages_of(sensors, &uav.id),
                velocity_noise_m_s: sensors.velocity_noise_m_s,
                gnss_velocity_bias: {
                    let mut rng = stream(seed, uav.id.as_str(), "gnss-velocity-bias");
                    let (rms, tau) = (sensors.gnss_velocity_bias_m_s, sensors.gnss_velocity_bias_time_s);
                    [(); 3].map(|()| SpectralProcess::new(&mut rng, rms, tau, 1.0, 16))
                },
                attitude_error: {
                    let mut rng = stream(seed, uav.id.as_str(), "attitude-error");
                    let tau = sensors.attitude_error_time_s;
                    let tilt = sensors.attitude_tilt_deg.to_radians();
                    let heading = sensors.attitude_heading_deg.to_radians();
                    // An autopilot filter's attitude error wanders, it does not shake: nothing
                    // faster than 0.05 Hz.
                    [tilt, tilt, heading].map(|rms| SpectralProcess::new(&mut rng, rms, tau, 0.05, 16))
                },
                timebase,
            })
            .collect()
    }
}

impl Source for PoseSource {
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)> {
        let t_s = self.ticks.next()?;
        let truth = world.state(self.index, t_s);
        let sigma = self.velocity_noise_m_s;
        let rng = &mut self.error.rng;
        let velocity_error =
            Enu::new(gaussian(&mut *rng) * sigma, gaussian(&mut *rng) * sigma, gaussian(&mut *rng) * sigma);
        let time = self.timebase.time(t_s);
        // Both error processes advance on every pose, so an outage leaves the rest of the run
        // as it would have been.
        let (rtk_error, gnss_error) = (self.error.sample(t_s), self.gnss_error.sample(t_s));
        let (error, fix) = if self.outages.iter().any(|o| o.spans(t_s)) {
            (gnss_error, FixKind::Gnss)
        } else {
            (rtk_error, FixKind::Rtk)
        };
        let velocity_error = match fix {
            FixKind::Rtk => velocity_error,
            _ => {
                let [e, n, u] = self.gnss_velocity_bias.each_ref().map(|axis| axis.eval(t_s)[0]);
                velocity_error.add(&Enu::new(e, n, u))
            }
        };
        Some((
            time,
            LogRecord::Pose(Pose {
                uav: self.uav.clone(),
                time,
                position: truth.position.add(&error),
                orientation: with_error(
                    &truth.attitude,
                    self.attitude_error.each_ref().map(|a| a.eval(t_s)[0]),
                ),
                velocity: truth.velocity.add(&velocity_error),
                fix,
            }),
        ))
    }
}

/// `attitude` turned by the small angles `[roll, pitch, yaw]` (rad) about its own body axes.
fn with_error(attitude: &Quaternion, [roll, pitch, yaw]: [f64; 3]) -> Quaternion {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        attitude.w, attitude.x, attitude.y, attitude.z,
    )) * UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    Quaternion { w: q.w, x: q.i, y: q.j, z: q.k }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::config::WindConfig;
    use crate::scenario::{RouteSpec, UavSpec};

    const ORIGIN: Geodetic = Geodetic::new(35.0, 139.0, 0.0);
    const TRUE_POSITION: [f64; 3] = [30.0, -40.0, 12.0];

    fn timebase() -> Timebase {
        Timebase::new(1_735_689_600)
    }

    /// UAVs `ids` hovering at [`TRUE_POSITION`] in a calm.
    fn hovering(ids: &[&str]) -> World {
        let uavs: Vec<UavSpec> = ids
            .iter()
            .map(|&id| UavSpec {
                id: UavId::new(id).unwrap(),
                route: RouteSpec {
                    waypoints: vec![TRUE_POSITION],
                    start_s: 0.0,
                    speed_m_s: 1.0,
                    accel_m_s2: 0.5,
                },
                yaw_deg: None,
                yaw_rate_deg_s: 0.0,
                wind: None,
                master: None,
                receiver: Default::default(),
                devices: vec![],
            })
            .collect();
        World::of_uavs(&uavs, &WindConfig::calm(), 1)
    }

    /// Every record of `source` as (scenario time s, record).
    fn drain(mut source: impl Source, world: &World) -> Vec<(f64, LogRecord)> {
        std::iter::from_fn(|| source.next_record(world)).map(|(t, r)| (timebase().seconds(t), r)).collect()
    }

    /// Checks `times` (s) are `1 / rate_hz` apart, the first within one period of 0.
    fn assert_ticks(times: &[f64], rate_hz: f64) {
        let period = 1.0 / rate_hz;
        assert!((0.0..period).contains(&times[0]), "first tick at {} s", times[0]);
        assert!(times.windows(2).all(|p| (p[1] - p[0] - period).abs() < 2e-9), "{rate_hz} Hz ticks");
    }

    fn mean_and_sigma(values: &[f64]) -> (f64, f64) {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt())
    }

    /// The RTK receiver with its bias switched off: its error is white noise only.
    fn unbiased_rtk() -> FixNoise {
        FixNoise { horizontal_bias_m: 0.0, vertical_bias_m: 0.0, ..FixNoise::rtk() }
    }

    #[test]
    fn each_receiver_fixes_at_its_configured_rate_and_rate_zero_turns_it_off() {
        // Over 100 s: 5 Hz GNSS makes 500 fixes, 10 Hz RTK 1000, the 20 Hz pose 2000, each
        // at a random phase within its first period.
        let world = hovering(&["a", "b"]);
        let sensors = SensorsConfig::default();
        let fixes = FixSource::all(&sensors, ORIGIN, timebase(), &world, 3, 100.0);
        let kinds: Vec<(&str, FixKind)> = fixes.iter().map(|f| (f.uav.as_str(), f.kind)).collect();
        assert_eq!(
            kinds,
            [("a", FixKind::Gnss), ("a", FixKind::Rtk), ("b", FixKind::Gnss), ("b", FixKind::Rtk)]
        );
        for source in fixes {
            let (kind, rate_hz, count) = match source.kind {
                FixKind::Rtk => (FixKind::Rtk, 10.0, 1000),
                _ => (FixKind::Gnss, 5.0, 500),
            };
            let records = drain(source, &world);
            assert_eq!(records.len(), count, "{kind:?} fixes");
            assert!(records.iter().all(|(_, r)| matches!(r, LogRecord::Gnss(g) if g.fix == kind)));
            assert_ticks(&records.iter().map(|(t, _)| *t).collect::<Vec<_>>(), rate_hz);
        }
        for source in PoseSource::all(&sensors, timebase(), &world, 3, 100.0) {
            let times: Vec<f64> = drain(source, &world).into_iter().map(|(t, _)| t).collect();
            assert_eq!(times.len(), 2000);
            assert_ticks(&times, 20.0);
        }
        let no_gnss = SensorsConfig { gnss: FixNoise { rate_hz: 0.0, ..FixNoise::gnss() }, ..sensors };
        let fixes = FixSource::all(&no_gnss, ORIGIN, timebase(), &world, 3, 100.0);
        assert!(fixes.len() == 2 && fixes.iter().all(|f| f.kind == FixKind::Rtk));
    }

    #[test]
    fn rtk_fix_errors_have_the_configured_sigma() {
        // Without the bias the error of a fix is white noise of 1 cm east and north and 2 cm
        // up (1σ). 20 000 fixes: each σ is known to 0.5 %, each mean to 4σ/√n ≈ 0.03σ.
        let world = hovering(&["a"]);
        let sensors = SensorsConfig { rtk: unbiased_rtk(), ..SensorsConfig::default() };
        let rtk = FixSource::all(&sensors, ORIGIN, timebase(), &world, 9, 2000.0).pop().unwrap();
        assert_eq!(rtk.kind, FixKind::Rtk);
        let errors: Vec<[f64; 3]> = drain(rtk, &world)
            .into_iter()
            .map(|(_, r)| match r {
                LogRecord::Gnss(g) => {
                    let e = Geodetic::new(g.lat_deg, g.lon_deg, g.alt_m).to_enu(&ORIGIN);
                    let [x, y, z] = TRUE_POSITION;
                    [e.east - x, e.north - y, e.up - z]
                }
                other => panic!("not a fix: {other:?}"),
            })
            .collect();
        assert_eq!(errors.len(), 20_000);
        for (i, axis, sigma) in [(0, "east", 0.01), (1, "north", 0.01), (2, "up", 0.02)] {
            let (mean, measured) = mean_and_sigma(&errors.iter().map(|e| e[i]).collect::<Vec<_>>());
            assert!(mean.abs() < 0.03 * sigma, "{axis}: mean error {mean} m");
            assert!((measured / sigma - 1.0).abs() < 0.03, "{axis}: σ {measured} m, configured {sigma} m");
        }
    }

    #[test]
    fn the_pose_velocity_has_the_configured_noise_and_the_pose_the_rtk_error() {
        // A hovering UAV's pose: velocity noise 0.02 m/s (1σ) on each axis around 0, the
        // position the RTK white noise around the truth, the attitude (its errors off) the
        // true one.
        let world = hovering(&["a"]);
        let sensors = SensorsConfig {
            rtk: unbiased_rtk(),
            attitude_tilt_deg: 0.0,
            attitude_heading_deg: 0.0,
            ..SensorsConfig::default()
        };
        let pose = PoseSource::all(&sensors, timebase(), &world, 9, 1000.0).pop().unwrap();
        let poses: Vec<Pose> = drain(pose, &world)
            .into_iter()
            .map(|(_, r)| match r {
                LogRecord::Pose(p) => p,
                other => panic!("not a pose: {other:?}"),
            })
            .collect();
        assert_eq!(poses.len(), 20_000);
        assert!(poses.iter().all(|p| p.orientation == Quaternion::IDENTITY && p.fix == FixKind::Rtk));
        let (mean, sigma) = mean_and_sigma(&poses.iter().map(|p| p.velocity.north).collect::<Vec<_>>());
        assert!(
            mean.abs() < 0.03 * 0.02 && (sigma / 0.02 - 1.0).abs() < 0.03,
            "velocity {mean} ± {sigma} m/s"
        );
        let (mean, sigma) =
            mean_and_sigma(&poses.iter().map(|p| p.position.up - TRUE_POSITION[2]).collect::<Vec<_>>());
        assert!(mean.abs() < 0.03 * 0.02 && (sigma / 0.02 - 1.0).abs() < 0.03, "up {mean} ± {sigma} m");
    }

    #[test]
    fn the_pose_attitude_errs_by_its_configured_tilt_and_heading_slowly() {
        // A hovering UAV facing east: over 2000 s (100 correlation times) the heading error
        // has an rms near 2° and the tilt (roll and pitch together) near √2 · 0.5°; 1 s apart
        // the heading error hardly moves.
        let world = hovering(&["a"]);
        let pose = PoseSource::all(&SensorsConfig::default(), timebase(), &world, 5, 2000.0).pop().unwrap();
        let poses: Vec<Pose> = drain(pose, &world)
            .into_iter()
            .filter_map(|(_, r)| match r {
                LogRecord::Pose(p) => Some(p),
                _ => None,
            })
            .collect();
        let heading: Vec<f64> = poses.iter().map(|p| p.orientation.yaw().to_degrees()).collect();
        let tilt: Vec<f64> = poses
            .iter()
            .map(|p| {
                p.orientation
                    .rotate(&ultraspot_protocol::BodyVector::new(0.0, 0.0, 1.0))
                    .up
                    .acos()
                    .to_degrees()
            })
            .collect();
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!((1.5..2.5).contains(&rms(&heading)), "heading error rms {:.2}°", rms(&heading));
        let tilt_rms = rms(&tilt);
        assert!((0.5..0.9).contains(&tilt_rms), "tilt rms {tilt_rms:.2}° (√2 · 0.5° = 0.71°)");
        let step = heading.windows(20).map(|w| (w[19] - w[0]).abs()).fold(0.0_f64, f64::max);
        assert!(step < 0.5, "the heading error moved {step:.2}° within a second");
        assert!(poses.iter().all(|p| (p.orientation.norm() - 1.0).abs() < 1e-9));
    }

    #[test]
    fn the_pose_and_the_rtk_fixes_of_a_uav_share_one_bias() {
        // With the white noise off, the pose error and the RTK fix error of one UAV are the
        // same slow bias at every instant; another UAV's receiver wanders on its own.
        let biased = FixNoise { horizontal_noise_m: 0.0, vertical_noise_m: 0.0, ..FixNoise::rtk() };
        let (a, b) = (UavId::new("a").unwrap(), UavId::new("b").unwrap());
        let mut fix = FixError::new(&biased, 4, &a, "rtk", "fix");
        let mut pose = FixError::new(&biased, 4, &a, "rtk", "pose");
        let mut other = FixError::new(&biased, 4, &b, "rtk", "fix");
        for t in [0.0, 1.3, 47.9] {
            let bias = fix.sample(t);
            assert!(bias.norm() > 1e-5, "a bias of 1–2 cm rms, not {bias:?}, at {t} s");
            assert_eq!(pose.sample(t), bias, "at {t} s");
            assert_ne!(other.sample(t), bias, "at {t} s");
        }
    }

    #[test]
    fn in_an_rtk_outage_the_rtk_receiver_is_silent_and_the_pose_is_the_plain_gnss_solution() {
        // b loses RTK from 40 to 70 s; a never does. GNSS: the receiver's own error, 1.5 m of
        // bias east and north (1σ): 30 s of it lie metres off, RTK within centimetres.
        let world = hovering(&["a", "b"]);
        let b = UavId::new("b").unwrap();
        let outage = RtkOutage { uavs: vec![b.clone()], from_s: 40.0, until_s: Some(70.0) };
        let sensors = SensorsConfig { rtk_outages: vec![outage], ..SensorsConfig::default() };
        let fixes = FixSource::all(&sensors, ORIGIN, timebase(), &world, 5, 100.0);
        for source in fixes.into_iter().filter(|f| f.kind == FixKind::Rtk) {
            let uav = source.uav.clone();
            let times: Vec<f64> = drain(source, &world).into_iter().map(|(t, _)| t).collect();
            let silent = times.iter().filter(|t| (40.0..70.0).contains(*t)).count();
            match uav.as_str() {
                "b" => assert_eq!((times.len(), silent), (700, 0), "b's RTK: 70 s of fixes at 10 Hz"),
                _ => assert_eq!(times.len(), 1000, "a's RTK throughout"),
            }
        }
        let poses = PoseSource::all(&sensors, timebase(), &world, 5, 100.0).pop().unwrap();
        let poses: Vec<(f64, Pose)> = drain(poses, &world)
            .into_iter()
            .filter_map(|(t, r)| match r {
                LogRecord::Pose(p) => Some((t, p)),
                _ => None,
            })
            .collect();
        assert_eq!(poses.len(), 2000, "the pose keeps its rate");
        let [x, y, z] = TRUE_POSITION;
        let error = |p: &Pose| p.position.sub(&Enu::new(x, y, z)).norm();
        for (t, pose) in &poses {
            let lost = (40.0..70.0).contains(t);
            assert_eq!(pose.fix, if lost { FixKind::Gnss } else { FixKind::Rtk }, "at {t} s");
            if !lost {
                assert!(error(pose) < 0.2, "RTK pose {} m off at {t} s", error(pose));
            }
        }
        let lost: Vec<f64> =
            poses.iter().filter(|(t, _)| (40.0..70.0).contains(t)).map(|(_, p)| error(p)).collect();
        let mean = lost.iter().sum::<f64>() / lost.len() as f64;
        assert!(mean > 0.3, "the plain GNSS pose wanders by metres, here {mean} m on average");
    }

    #[test]
    fn a_plain_gnss_poses_velocity_errs_slowly_and_an_rtk_ones_does_not() {
        // Hovering, so the true velocity is 0: averaged over 5 s (100 poses) the white 2 cm/s
        // shrinks to 2 mm/s, and what remains is the slow 3 cm/s (1σ per axis, 30 s
        // correlated) of plain GNSS. Over 50 UAV-runs of 100 s each axis' 5 s means have an
        // rms near 3 cm/s on GNSS, under 4 mm/s on RTK.
        let world = hovering(&["a"]);
        let rms_of_means = |sensors: &SensorsConfig| {
            let mut squares = Vec::new();
            for seed in 0..50 {
                let source = PoseSource::all(sensors, timebase(), &world, seed, 100.0).pop().unwrap();
                let east: Vec<f64> = drain(source, &world)
                    .into_iter()
                    .filter_map(|(_, r)| match r {
                        LogRecord::Pose(p) => Some(p.velocity.east),
                        _ => None,
                    })
                    .collect();
                squares.extend(east.chunks(100).map(|c| (c.iter().sum::<f64>() / c.len() as f64).powi(2)));
            }
            (squares.iter().sum::<f64>() / squares.len() as f64).sqrt()
        };
        let rtk = rms_of_means(&SensorsConfig::default());
        let outage = RtkOutage { uavs: Vec::new(), from_s: 0.0, until_s: None };
        let gnss = rms_of_means(&SensorsConfig { rtk_outages: vec![outage], ..SensorsConfig::default() });
        assert!(rtk < 0.004, "RTK: {rtk} m/s");
        assert!((0.02..0.04).contains(&gnss), "GNSS: {gnss} m/s");
    }
}
