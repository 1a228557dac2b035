//! Position sensors for the baselines: GNSS and RTK-GNSS fixes, and the navigation pose.
//!
//! A fix error is a slow bias (a smooth random process, the multipath and atmosphere part
//! that makes GNSS wander by metres) plus white noise per fix. The pose a UAV publishes is its
//! autopilot's RTK-aided solution: the RTK error process of the same UAV (so pose and RTK
//! fixes agree as they would on a real UAV), the true attitude (IMU) and a noisy velocity.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use ultraspot_protocol::log::{GnssFix, LogRecord};
use ultraspot_protocol::{CommonTime, Enu, FixKind, Geodetic, Pose, UavId};

use crate::noise::{SpectralProcess, gaussian, stream};
use crate::scenario::{Scenario, Timebase};
use crate::simulation::Source;
use crate::world::World;

/// The error model and rate of one kind of satellite fix. A table in a scenario file replaces
/// the whole model, so it must give every field.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixNoise {
    /// Fixes per second, Hz; 0 disables the sensor.
    pub rate_hz: f64,
    /// Standard deviation of the slow bias, east and north each, m.
    pub horizontal_bias_m: f64,
    /// Standard deviation of the slow bias, up, m.
    pub vertical_bias_m: f64,
    /// Correlation time of the bias, s.
    pub bias_time_s: f64,
    /// White noise per fix, east and north each, m (1σ).
    pub horizontal_noise_m: f64,
    /// White noise per fix, up, m (1σ).
    pub vertical_noise_m: f64,
}

impl FixNoise {
    /// A single-frequency GNSS receiver: 5 Hz, metres of wander.
    pub fn gnss() -> FixNoise {
        FixNoise {
            rate_hz: 5.0,
            horizontal_bias_m: 1.5,
            vertical_bias_m: 3.0,
            bias_time_s: 60.0,
            horizontal_noise_m: 0.3,
            vertical_noise_m: 0.6,
        }
    }

    /// An RTK-GNSS receiver with a fixed solution: 10 Hz, centimetres.
    pub fn rtk() -> FixNoise {
        FixNoise {
            rate_hz: 10.0,
            horizontal_bias_m: 0.01,
            vertical_bias_m: 0.02,
            bias_time_s: 10.0,
            horizontal_noise_m: 0.01,
            vertical_noise_m: 0.02,
        }
    }

    fn check(&self) -> Result<(), (String, String)> {
        let values = [
            ("rate_hz", self.rate_hz),
            ("horizontal_bias_m", self.horizontal_bias_m),
            ("vertical_bias_m", self.vertical_bias_m),
            ("horizontal_noise_m", self.horizontal_noise_m),
            ("vertical_noise_m", self.vertical_noise_m),
        ];
        if let Some((name, _)) = values.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
            return Err(((*name).to_owned(), "must be ≥ 0".to_owned()));
        }
        if !(self.bias_time_s > 0.0 && self.bias_time_s.is_finite()) {
            return Err(("bias_time_s".to_owned(), "must be > 0 s".to_owned()));
        }
        Ok(())
    }
}

/// Every position sensor of a scenario (`[sensors]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// Rate of the `pose` records, Hz.
    pub pose_rate_hz: f64,
    /// White noise of the pose velocity, per axis, m/s (1σ).
    pub velocity_noise_m_s: f64,
    pub gnss: FixNoise,
    pub rtk: FixNoise,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsConfig {
            pose_rate_hz: 20.0,
            velocity_noise_m_s: 0.02,
            gnss: FixNoise::gnss(),
            rtk: FixNoise::rtk(),
        }
    }
}

impl SensorsConfig {
    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        if !(self.pose_rate_hz > 0.0 && self.pose_rate_hz.is_finite()) {
            return Err(("pose_rate_hz".into(), "must be > 0 Hz".into()));
        }
        if !(self.velocity_noise_m_s >= 0.0 && self.velocity_noise_m_s.is_finite()) {
            return Err(("velocity_noise_m_s".into(), "must be ≥ 0 m/s".into()));
        }
        self.gnss.check().map_err(|(f, p)| (format!("gnss.{f}"), p))?;
        self.rtk.check().map_err(|(f, p)| (format!("rtk.{f}"), p))
    }
}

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
}

/// The `pose` records of one UAV.
pub struct PoseSource {
    /// The UAV whose navigation pose this is.
    pub uav: UavId,
    index: usize,
    ticks: Ticks,
    error: FixError,
    velocity_noise_m_s: f64,
    timebase: Timebase,
}

impl FixSource {
    /// The GNSS and RTK receivers of every UAV (those with a rate above 0).
    pub fn all(scenario: &Scenario, world: &World, seed: u64, end_s: f64) -> Vec<FixSource> {
        let mut sources = Vec::new();
        for (index, uav) in world.uavs.iter().enumerate() {
            let receivers = [
                (FixKind::Gnss, "gnss", &scenario.sensors.gnss),
                (FixKind::Rtk, "rtk", &scenario.sensors.rtk),
            ];
            for (kind, receiver, noise) in receivers {
                if noise.rate_hz <= 0.0 {
                    continue;
                }
                let error = FixError::new(noise, seed, &uav.id, receiver, "fix");
                let mut tick_rng = stream(seed, uav.id.as_str(), &format!("{receiver}-ticks"));
                sources.push(FixSource {
                    uav: uav.id.clone(),
                    index,
                    kind,
                    ticks: Ticks::new(noise.rate_hz, &mut tick_rng, end_s),
                    error,
                    origin: scenario.origin,
                    timebase: scenario.timebase(),
                });
            }
        }
        sources
    }
}

impl Source for FixSource {
    fn next_record(&mut self, world: &World) -> Option<(CommonTime, LogRecord)> {
        let t_s = self.ticks.next()?;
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
    pub fn all(scenario: &Scenario, world: &World, seed: u64, end_s: f64) -> Vec<PoseSource> {
        world
            .uavs
            .iter()
            .enumerate()
            .map(|(index, uav)| PoseSource {
                uav: uav.id.clone(),
                index,
                ticks: Ticks::new(
                    scenario.sensors.pose_rate_hz,
                    &mut stream(seed, uav.id.as_str(), "pose-ticks"),
                    end_s,
                ),
                error: FixError::new(&scenario.sensors.rtk, seed, &uav.id, "rtk", "pose"),
                velocity_noise_m_s: scenario.sensors.velocity_noise_m_s,
                timebase: scenario.timebase(),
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
        Some((
            time,
            LogRecord::Pose(Pose {
                uav: self.uav.clone(),
                time,
                position: truth.position.add(&self.error.sample(t_s)),
                orientation: truth.attitude,
                velocity: truth.velocity.add(&velocity_error),
                fix: FixKind::Rtk,
            }),
        ))
    }
}
