//! Scoring one prediction against the ground truth of its pass, and summarising many.
//!
//! The paper's errors (its eq. `errors_eval`) are |t_ent,predicted − t_ent,GT| and the same for
//! exit. Positions follow from times through the relative speed of the visitor through the
//! footprint: the spot rides on its owner, so in scenario 2 that is the closing speed. The
//! paper's estimated width (1.2064 m) is likewise the distance flown between the predicted
//! entry and exit.

use serde::Serialize;
use ultraspot_protocol::CommonTime;
use ultraspot_protocol::log::Truth;

/// The errors of one prediction of one pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Score {
    /// Predicted minus true entry time, ms (negative: predicted early).
    pub entry_error_ms: f64,
    /// Predicted minus true exit time, ms.
    pub exit_error_ms: f64,
    /// Distance along the track between the predicted and the true entry point, cm (≥ 0).
    pub entry_position_cm: f64,
    /// Width of the spot between the predicted entry and exit points, m.
    pub width_m: f64,
}

/// Scores predicted entry and exit instants against `truth`, for a visitor that crosses the
/// footprint at `speed_mps` (m/s, relative to the spot).
pub fn score(entry: CommonTime, exit: CommonTime, truth: &Truth, speed_mps: f64) -> Score {
    let ms = |predicted: CommonTime, real: CommonTime| predicted.nanos_since(real) as f64 / 1e6;
    let entry_error_ms = ms(entry, truth.entry_time);
    Score {
        entry_error_ms,
        exit_error_ms: ms(exit, truth.exit_time),
        entry_position_cm: entry_error_ms.abs() * 1e-3 * speed_mps * 100.0,
        width_m: exit.secs_since(entry) * speed_mps,
    }
}

/// Width of the true footprint along the track, m.
pub fn true_width_m(truth: &Truth, speed_mps: f64) -> f64 {
    truth.exit_time.secs_since(truth.entry_time) * speed_mps
}

/// Median and 90th percentile of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub median: f64,
    pub p90: f64,
}

impl Spread {
    /// The spread of `values` (linear interpolation between order statistics); `None` when
    /// there are none.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Spread> {
        let mut sorted: Vec<f64> = values.into_iter().filter(|v| !v.is_nan()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        Some(Spread { median: quantile(&sorted, 0.5), p90: quantile(&sorted, 0.9) })
    }
}

/// The `q` quantile of an ascending, non-empty slice.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let position = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (low, high) = (position.floor() as usize, position.ceil() as usize);
    sorted[low] + (sorted[high] - sorted[low]) * (position - low as f64)
}
