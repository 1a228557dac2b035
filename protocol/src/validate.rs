//! Range checks applied to every decoded message and log record.
//!
//! serde only checks shapes; these checks catch values that decode fine but would poison an
//! estimator (NaN, an RSSI of +40 dBm, a phase outside (−π, π], a quaternion that is not one).

use std::f64::consts::PI;

use crate::geo::{Enu, QUATERNION_NORM_TOLERANCE, Quaternion};
use crate::time::CommonTime;

/// Lowest RSSI a Wi-Wi report may carry, in dBm.
pub const RSSI_MIN_DBM: f64 = -130.0;
/// Highest RSSI a Wi-Wi report may carry, in dBm.
pub const RSSI_MAX_DBM: f64 = 0.0;

/// A value that decoded but is not acceptable. `field` is the path of the offending field,
/// e.g. `position.east` or `entries[3].entry_time`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("field `{field}` {problem}")]
pub struct InvalidField {
    pub field: String,
    pub problem: String,
}

pub type Validation = Result<(), InvalidField>;

fn invalid(field: &str, problem: impl Into<String>) -> InvalidField {
    InvalidField { field: field.to_owned(), problem: problem.into() }
}

/// Prefixes the field path of an error from a nested value (`inner` → `outer.inner`).
pub fn nested(prefix: &str, result: Validation) -> Validation {
    result.map_err(|e| InvalidField { field: format!("{prefix}.{}", e.field), problem: e.problem })
}

pub fn finite(field: &str, v: f64) -> Validation {
    if v.is_finite() { Ok(()) } else { Err(invalid(field, format!("is {v}, not a finite number"))) }
}

pub fn in_range(field: &str, v: f64, min: f64, max: f64, unit: &str) -> Validation {
    finite(field, v)?;
    if (min..=max).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("is {v} {unit}, outside {min}…{max} {unit}")))
    }
}

pub fn positive(field: &str, v: f64, unit: &str) -> Validation {
    finite(field, v)?;
    if v > 0.0 { Ok(()) } else { Err(invalid(field, format!("is {v} {unit}, must be > 0"))) }
}

pub fn enu(field: &str, v: &Enu) -> Validation {
    finite(&format!("{field}.east"), v.east)?;
    finite(&format!("{field}.north"), v.north)?;
    finite(&format!("{field}.up"), v.up)
}

/// A radio's offset from its UAV's body centre: each named component finite and within
/// `max_m` metres.
pub fn mount(field: &str, components: [(&str, f64); 3], max_m: f64) -> Validation {
    for (name, v) in components {
        in_range(&format!("{field}.{name}"), v, -max_m, max_m, "m")?;
    }
    Ok(())
}

pub fn unit_vector(field: &str, v: &Enu) -> Validation {
    enu(field, v)?;
    let n = v.norm();
    if (n - 1.0).abs() <= QUATERNION_NORM_TOLERANCE {
        Ok(())
    } else {
        Err(invalid(field, format!("has length {n}, must be a unit vector")))
    }
}

pub fn quaternion(field: &str, q: &Quaternion) -> Validation {
    for (name, v) in [("w", q.w), ("x", q.x), ("y", q.y), ("z", q.z)] {
        finite(&format!("{field}.{name}"), v)?;
    }
    let n = q.norm();
    if (n - 1.0).abs() <= QUATERNION_NORM_TOLERANCE {
        Ok(())
    } else {
        Err(invalid(field, format!("has norm {n}, must be a unit quaternion")))
    }
}

/// Phase as reported by Wi-Wi: radians in (−π, π].
pub fn phase(field: &str, v: f64) -> Validation {
    finite(field, v)?;
    if v > -PI && v <= PI { Ok(()) } else { Err(invalid(field, format!("is {v} rad, outside (−π, π]"))) }
}

pub fn rssi(field: &str, v: f64) -> Validation {
    in_range(field, v, RSSI_MIN_DBM, RSSI_MAX_DBM, "dBm")
}

pub fn time(field: &str, t: CommonTime) -> Validation {
    if t.as_nanos() >= 0 {
        Ok(())
    } else {
        Err(invalid(field, format!("is {} ns, before the epoch", t.as_nanos())))
    }
}

/// `later` must not be before `earlier`.
pub fn ordered(earlier_field: &str, earlier: CommonTime, later_field: &str, later: CommonTime) -> Validation {
    time(earlier_field, earlier)?;
    time(later_field, later)?;
    if later >= earlier { Ok(()) } else { Err(invalid(later_field, format!("is before `{earlier_field}`"))) }
}

pub fn max_len(field: &str, len: usize, max: usize) -> Validation {
    if len <= max { Ok(()) } else { Err(invalid(field, format!("has {len} entries, the limit is {max}"))) }
}

pub fn non_negative_nanos(field: &str, ns: i64) -> Validation {
    if ns >= 0 { Ok(()) } else { Err(invalid(field, format!("is {ns} ns, must be ≥ 0"))) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_interval_is_half_open() {
        assert!(phase("p", PI).is_ok());
        assert!(phase("p", -PI).is_err());
        assert!(phase("p", 0.0).is_ok());
        assert!(phase("p", f64::NAN).is_err());
        assert!(phase("p", 3.2).is_err());
    }

    #[test]
    fn errors_name_the_field() {
        let e = nested("pose", rssi("rssi_dbm", 3.0)).unwrap_err();
        assert_eq!(e.to_string(), "field `pose.rssi_dbm` is 3 dBm, outside -130…0 dBm");
        let e = quaternion("orientation", &Quaternion { w: 0.5, x: 0.0, y: 0.0, z: 0.0 }).unwrap_err();
        assert_eq!(e.field, "orientation");
    }
}
