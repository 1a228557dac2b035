//! The ground's reflection on a Wi-Wi link: the two-ray model.
//!
//! Beside the direct ray the receiver hears the one the ground reflects, from the image of the
//! transmitter below the ground plane (Rappaport, *Wireless Communications*, §4.6). The sum is
//! the direct field times 1 + ρ·e^{−jkΔ}, Δ the extra path of the reflected ray and
//! ρ = Γ·g·d / d_r: the Fresnel coefficient Γ of a flat ground for vertical polarisation, the
//! gain g of upright half-wave dipoles at both ends towards the ground relative to their gain
//! along the direct ray, and the spreading over the longer path. The link's phase then
//! ripples by arg(1 + ρ·e^{−jkΔ}) and its RSSI by 20·log₁₀|1 + ρ·e^{−jkΔ}| as the geometry
//! changes.
//!
//! High above the ground (the fly-bys' 50 m) the dipoles hardly look down and the reflected
//! path is twice as long: ρ is a few hundredths, millimetres of range. Near the ground (a
//! ground station's master 0.2 m up, a visitor at 5 m) the reflected ray comes in at a few
//! degrees, where Γ nears −1 and ρ reaches a third: up to 2 cm of range and fades of a few
//! dB, which change within metres of flight.

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::Complex;
use ultraspot_protocol::Enu;

use crate::config::ChannelConfig;

/// What the reflected ray does to the direct one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ripple {
    /// Added to the carrier phase, rad.
    pub phase_rad: f64,
    /// Added to the RSSI, dB (negative in a fade).
    pub gain_db: f64,
}

impl Ripple {
    pub const NONE: Ripple = Ripple { phase_rad: 0.0, gain_db: 0.0 };
}

/// The flat ground of a scenario, as a reflector at one carrier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// Height of the ground plane in the scenario frame, m.
    up_m: f64,
    /// Complex relative permittivity ε_r − j·60·σ·λ.
    permittivity: Complex<f64>,
    /// Wavenumber 2π/λ, rad/m.
    wavenumber: f64,
}

/// The deepest fade the model reports, dB: the sum of two rays that cancel exactly is a
/// measure-zero case the receiver's noise floor hides anyway.
const DEEPEST_FADE_DB: f64 = -40.0;

impl Ground {
    /// The ground of `channel`, or `None` when its reflection is off.
    pub fn of(channel: &ChannelConfig) -> Option<Ground> {
        channel.ground_reflection.then(|| Ground {
            up_m: channel.ground_up_m,
            permittivity: Complex::new(
                channel.ground_permittivity,
                -60.0 * channel.ground_conductivity_s_m * channel.wavelength_m,
            ),
            wavenumber: TAU / channel.wavelength_m,
        })
    }

    /// The ripple on the link between antennas at `a` and `b` (ENU, m). Either antenna at or
    /// below the ground: no image, no ripple.
    pub fn ripple(&self, a: &Enu, b: &Enu) -> Ripple {
        let (ha, hb) = (a.up - self.up_m, b.up - self.up_m);
        if ha <= 0.0 || hb <= 0.0 {
            return Ripple::NONE;
        }
        let horizontal = (a.east - b.east).hypot(a.north - b.north);
        let direct = horizontal.hypot(ha - hb);
        let reflected = horizontal.hypot(ha + hb);
        // Both rays leave one dipole and reach the other at these elevations (the pattern is
        // symmetric, so the sign does not matter).
        let direct_elevation = (ha - hb).abs().atan2(horizontal);
        let grazing = (ha + hb).atan2(horizontal);
        let direct_gain = dipole_gain(direct_elevation).powi(2);
        if direct_gain <= f64::EPSILON || direct <= f64::EPSILON {
            // Straight above each other: the direct ray is in both dipoles' nulls.
            return Ripple::NONE;
        }
        let gain = dipole_gain(grazing).powi(2) / direct_gain;
        let rho = self.fresnel_vertical(grazing) * (gain * direct / reflected);
        let total =
            Complex::new(1.0, 0.0) + rho * Complex::from_polar(1.0, -self.wavenumber * (reflected - direct));
        Ripple { phase_rad: total.arg(), gain_db: (20.0 * total.norm().log10()).max(DEEPEST_FADE_DB) }
    }

    /// The ground's reflection coefficient for vertical polarisation at grazing angle
    /// `grazing` (rad): −1 at grazing, about 0 at the Brewster angle, (ε − √ε)/(ε + √ε)
    /// straight down.
    fn fresnel_vertical(&self, grazing: f64) -> Complex<f64> {
        let eps = self.permittivity;
        let (sin, cos) = grazing.sin_cos();
        let root = (eps - cos * cos).sqrt();
        (eps * sin - root) / (eps * sin + root)
    }
}

/// The field gain of an upright half-wave dipole at `elevation` (rad above or below the
/// horizon), relative to its gain along the horizon: cos(π/2·sin e) / cos e.
fn dipole_gain(elevation: f64) -> f64 {
    let cos = elevation.cos();
    if cos <= 1e-9 { 0.0 } else { (FRAC_PI_2 * elevation.sin()).cos() / cos }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ITU-R P.527's medium dry ground at the Wi-Wi carrier.
    fn ground() -> Ground {
        Ground::of(&ChannelConfig::default()).expect("the default channel reflects off the ground")
    }

    #[test]
    fn the_reflection_coefficient_runs_from_minus_one_at_grazing_through_brewster_to_normal() {
        let g = ground();
        assert!((g.fresnel_vertical(1e-6) + 1.0).norm() < 1e-3, "−1 at grazing");
        // Brewster's angle of ε_r = 15: atan(1/√15) = 14.5°.
        let brewster = (1.0 / 15f64.sqrt()).atan();
        assert!(g.fresnel_vertical(brewster).norm() < 0.02, "{}", g.fresnel_vertical(brewster));
        // Straight down: (15 − √15)/(15 + √15) = 0.590 (the loss term barely changes it).
        let normal = g.fresnel_vertical(FRAC_PI_2);
        assert!((normal.re - 0.590).abs() < 0.005 && normal.im.abs() < 0.01, "{normal}");
    }

    #[test]
    fn a_dipole_hears_the_horizon_and_not_the_zenith() {
        assert_eq!(dipole_gain(0.0), 1.0);
        assert!(dipole_gain(FRAC_PI_2) == 0.0 && dipole_gain(-FRAC_PI_2) == 0.0);
        // 45°: cos(π/2·0.7071) / 0.7071 = 0.6279.
        assert!((dipole_gain(FRAC_PI_2 / 2.0) - 0.6279).abs() < 1e-4);
    }

    #[test]
    fn high_above_the_ground_the_ripple_is_millimetres_and_near_it_centimetres() {
        let g = ground();
        let wavelength = ChannelConfig::default().wavelength_m;
        let range_mm = |r: Ripple| r.phase_rad.abs() / TAU * wavelength * 1e3;
        // The fly-bys: 50 and 55 m up, 7–60 m apart. Worst case over the approach.
        let high = (7..=60)
            .map(|x| g.ripple(&Enu::new(0.0, 0.0, 50.0), &Enu::new(f64::from(x), 5.0, 55.0)))
            .fold(0.0_f64, |worst, r| worst.max(range_mm(r)));
        // The same sums by hand (Python, 1 m steps): 2.10 mm, ρ at most 0.047.
        assert!((1.9..2.3).contains(&high), "fly-by altitude: {high:.2} mm");
        // A ground station's master 0.2 m up, the visitor 5 m up and 5–45 m off.
        let low: Vec<Ripple> =
            (5..=45).map(|x| g.ripple(&Enu::new(0.0, 0.0, 0.2), &Enu::new(f64::from(x), 5.0, 5.0))).collect();
        let worst = low.iter().fold(0.0_f64, |w, r| w.max(range_mm(*r)));
        // By hand: 19.3 mm (ρ up to 0.37, at 5 and 45 m) and a fade of −2.6 dB (at 10 m);
        // at 20 m, near the Brewster angle, ρ is 0.011.
        assert!((18.0..20.5).contains(&worst), "near the ground: {worst:.1} mm");
        let deepest = low.iter().fold(0.0_f64, |w, r| w.min(r.gain_db));
        assert!((-2.8..-2.4).contains(&deepest), "a fade of a few dB: {deepest:.2} dB");
    }

    #[test]
    fn the_ripple_is_symmetric_in_its_ends_and_off_below_the_ground() {
        let g = ground();
        let (a, b) = (Enu::new(0.0, 0.0, 0.2), Enu::new(20.0, 5.0, 5.0));
        assert_eq!(g.ripple(&a, &b), g.ripple(&b, &a));
        assert_eq!(g.ripple(&Enu::new(0.0, 0.0, -0.1), &b), Ripple::NONE);
        let off = ChannelConfig { ground_reflection: false, ..ChannelConfig::default() };
        assert_eq!(Ground::of(&off), None);
    }
}
