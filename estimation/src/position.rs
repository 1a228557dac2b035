//! The prior-work baseline: entry and exit from position fixes alone.
//!
//! Each UAV's recent fixes (RTK-GNSS or plain GNSS, [`GnssFix`] or a [`Pose`] of that fix
//! kind) are fitted with a straight constant-velocity line; the visitor's position relative
//! to the spot centre (placed from the owner's line as at the lock) is then extrapolated along
//! the relative velocity to where the pass model's footprint begins and ends. Any flight
//! direction works: the track frame is the relative velocity. Fixes carry no attitude, so the
//! receiver's mount is taken as if the body faced along the track.

use std::collections::VecDeque;

use ultraspot_protocol::log::GnssFix;
use ultraspot_protocol::{CommonTime, Enu, EstimateMethod, FixKind, Geodetic, Pose, UavId};

use super::{AlongTrackState, InputError, PassEstimator, PassSetup, Prediction, SetupError, TrackFrame};

/// Parameters of the position baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionConfig {
    /// Fixes older than this before the newest are dropped from the fit, ns.
    pub window_ns: i64,
    /// One σ of an RTK position, m, per axis.
    pub rtk_sigma_m: f64,
    /// One σ of a plain GNSS position, m, per axis.
    pub gnss_sigma_m: f64,
}

impl Default for PositionConfig {
    fn default() -> Self {
        Self { window_ns: 2_000_000_000, rtk_sigma_m: 0.02, gnss_sigma_m: 2.0 }
    }
}

/// A least-squares line p(t) = p̄ + v·(t − t̄) through recent positions of one UAV.
#[derive(Debug, Clone, Default)]
struct Track {
    fixes: VecDeque<(CommonTime, Enu)>,
}

/// A fitted line evaluated at an instant, with the variance factors of its position and
/// velocity (multiply by σ² of one fix).
#[derive(Debug, Clone, Copy)]
struct Line {
    position: Enu,
    velocity: Enu,
    /// [var(p)/σ², cov(p, v)/σ², var(v)/σ²] in [1, 1/s, 1/s²].
    factors: [f64; 3],
}

impl Track {
    fn push(&mut self, time: CommonTime, position: Enu, window_ns: i64) -> Result<(), InputError> {
        if self.fixes.back().is_some_and(|(t, _)| time <= *t) {
            return Err(InputError::OutOfOrder);
        }
        self.fixes.push_back((time, position));
        while self.fixes.front().is_some_and(|(t, _)| time.nanos_since(*t) > window_ns) {
            self.fixes.pop_front();
        }
        Ok(())
    }

    fn line_at(&self, time: CommonTime) -> Option<Line> {
        let (origin, _) = *self.fixes.front()?;
        let n = self.fixes.len() as f64;
        let secs = |t: CommonTime| t.secs_since(origin);
        let mean_t = self.fixes.iter().map(|(t, _)| secs(*t)).sum::<f64>() / n;
        let mean_p = self.fixes.iter().fold(Enu::ZERO, |acc, (_, p)| acc.add(p)).scale(1.0 / n);
        let sxx: f64 = self.fixes.iter().map(|(t, _)| (secs(*t) - mean_t).powi(2)).sum();
        let dt = secs(time) - mean_t;
        if sxx <= 0.0 {
            // One fix (or several at one instant): a position but no velocity.
            return Some(Line { position: mean_p, velocity: Enu::ZERO, factors: [1.0 / n, 0.0, 0.0] });
        }
        let sxy = self
            .fixes
            .iter()
            .fold(Enu::ZERO, |acc, (t, p)| acc.add(&p.sub(&mean_p).scale(secs(*t) - mean_t)));
        let velocity = sxy.scale(1.0 / sxx);
        Some(Line {
            position: mean_p.add(&velocity.scale(dt)),
            velocity,
            factors: [1.0 / n + dt * dt / sxx, dt / sxx, 1.0 / sxx],
        })
    }
}

/// Where the positions of a track come from. Poses are ENU in their log's frame and fixes are
/// geodetic, put in a local frame around the first fix: the two frames differ by an unknown
/// offset, so one estimator never mixes them.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Frame {
    /// Geodetic fixes around this origin (the first fix received).
    Fixes(Geodetic),
    Poses,
}

/// Position extrapolation from RTK or GNSS fixes (method [`EstimateMethod::Rtk`] or `Gnss`).
/// The first input of the right fix kind, a fix or a pose, decides which of the two it uses.
#[derive(Debug, Clone)]
pub struct PositionEstimator {
    setup: PassSetup,
    source: FixKind,
    config: PositionConfig,
    frame: Option<Frame>,
    visitor: Track,
    owner: Track,
}

impl PositionEstimator {
    /// An estimator that uses only fixes of kind `source` (`Rtk` or `Gnss`).
    pub fn new(setup: &PassSetup, source: FixKind, config: PositionConfig) -> Result<Self, SetupError> {
        setup.validate()?;
        if source == FixKind::None {
            return Err(SetupError::NotAFixSource);
        }
        Ok(Self {
            setup: setup.clone(),
            source,
            config,
            frame: None,
            visitor: Track::default(),
            owner: Track::default(),
        })
    }

    fn sigma_m(&self) -> f64 {
        match self.source {
            FixKind::Rtk => self.config.rtk_sigma_m,
            _ => self.config.gnss_sigma_m,
        }
    }

    fn push(&mut self, uav: &UavId, time: CommonTime, position: Enu) -> Result<(), InputError> {
        if !position.is_finite() {
            return Err(InputError::Invalid);
        }
        let window_ns = self.config.window_ns;
        if *uav == self.setup.visitor {
            self.visitor.push(time, position, window_ns)
        } else if *uav == self.setup.owner {
            self.owner.push(time, position, window_ns)
        } else {
            Err(InputError::NotInPass)
        }
    }
}

impl PassEstimator for PositionEstimator {
    fn method(&self) -> EstimateMethod {
        match self.source {
            FixKind::Rtk => EstimateMethod::Rtk,
            _ => EstimateMethod::Gnss,
        }
    }

    fn on_fix(&mut self, fix: &GnssFix) -> Result<(), InputError> {
        if fix.fix != self.source {
            return Ok(());
        }
        match *self.frame.get_or_insert(Frame::Fixes(fix.geodetic())) {
            Frame::Fixes(origin) => self.push(&fix.uav, fix.time, fix.geodetic().to_enu(&origin)),
            Frame::Poses => Ok(()),
        }
    }

    fn on_pose(&mut self, pose: &Pose) -> Result<(), InputError> {
        if pose.fix != self.source || *self.frame.get_or_insert(Frame::Poses) != Frame::Poses {
            return Ok(());
        }
        self.push(&pose.uav, pose.time, pose.position)
    }

    fn predict(&self, now: CommonTime) -> Option<Prediction> {
        let (time, _) = *self.visitor.fixes.back()?;
        let visitor = self.visitor.line_at(time)?;
        let owner = self.owner.line_at(time)?;
        // A fixed spot keeps its place relative to where the owner was at the lock: fixes are
        // in a frame of their own, in which the announced centre is not known.
        let spot = &self.setup.spot;
        let centre_velocity = if spot.carried { owner.velocity } else { Enu::ZERO };
        let relative = visitor.position.sub(&owner.position.add(&spot.from_owner));
        let frame = TrackFrame::along(&visitor.velocity.sub(&centre_velocity))?;
        let speed = visitor.velocity.sub(&centre_velocity).dot(&frame.forward);
        if speed <= 0.0 {
            return None;
        }
        // Both fits are independent: their variances add, per axis; along one unit direction
        // the per-axis σ² carries over unchanged.
        let variance = self.sigma_m().powi(2);
        let f = |i: usize| (visitor.factors[i] + owner.factors[i]) * variance;
        let (along, left, up) = frame.components(&relative);
        let state = AlongTrackState {
            time,
            position_m: along,
            speed_mps: speed,
            covariance: [[f(0), f(1)], [f(1), f(2)]],
        };
        let r = self.setup.receiver;
        let receiver =
            frame.forward.scale(r.forward).add(&frame.left.scale(r.left)).add(&Enu::new(0.0, 0.0, r.up));
        let crossing = spot
            .crossing(&frame, left, up, &receiver)
            .unwrap_or((self.setup.geometry.entry_along_m, self.setup.geometry.exit_along_m));
        state.prediction(now, crossing, visitor.position.distance(&owner.position), self.method())
    }
}
