//! Seeded randomness: keyed streams and smooth random processes.
//!
//! Every random quantity of a run comes from a stream keyed by (run seed, UAV or device, purpose).
//! Agent processes that simulate the same scenario therefore draw the same numbers for the same
//! UAV without sharing memory, and adding a device or a sensor does not shift the draws of any
//! other one.

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random stream for one purpose of one part of the world.
///
/// `owner` names the UAV or device (`"b"`, `"b/w1"`), `purpose` what is drawn (`"wind"`,
/// `"loss"`). The key is hashed with FNV-1a, a fixed function, so streams stay the same across
/// platforms and Rust releases (unlike `std`'s `DefaultHasher`).
pub fn stream(seed: u64, owner: &str, purpose: &str) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    for (i, chunk) in key.chunks_exact_mut(8).enumerate() {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ (i as u64);
        for byte in seed
            .to_le_bytes()
            .iter()
            .chain(b"\0")
            .chain(owner.as_bytes())
            .chain(b"\0")
            .chain(purpose.as_bytes())
        {
            h = (h ^ u64::from(*byte)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        chunk.copy_from_slice(&h.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// A standard normal draw (Box–Muller), so that no distribution crate is needed for one function.
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    // 1 − u lies in (0, 1], so the logarithm is finite.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (TAU * v).cos()
}

/// A smooth stationary random signal that is a pure function of time.
///
/// Random-phase spectral synthesis: a sum of cosines whose angular frequencies are drawn from
/// the Lorentzian spectrum of an Ornstein–Uhlenbeck process with correlation time τ, truncated
/// at a highest frequency so that the signal (and the tilt it causes) stays smooth. Unlike an
/// integrated OU process its value at any instant costs one evaluation, needs no history, and
/// has analytic first and second derivatives.
#[derive(Debug, Clone)]
pub struct SpectralProcess {
    /// (amplitude, angular frequency rad/s, phase rad) of each component.
    components: Vec<(f64, f64, f64)>,
}

impl SpectralProcess {
    /// A process with standard deviation `rms` (in the unit of the signal), correlation time
    /// `correlation_time_s` (s) and no component above `max_frequency_hz` (Hz).
    pub fn new(
        rng: &mut impl Rng,
        rms: f64,
        correlation_time_s: f64,
        max_frequency_hz: f64,
        count: usize,
    ) -> Self {
        if rms <= 0.0 || count == 0 {
            return SpectralProcess { components: Vec::new() };
        }
        // Equal amplitudes: each cosine carries variance a²/2, so the sum carries rms².
        let amplitude = rms * (2.0 / count as f64).sqrt();
        let tau = correlation_time_s.max(1e-6);
        // Inverse CDF of the one-sided Lorentzian 1/(1 + (ωτ)²), truncated at ω_max.
        let u_max = (TAU * max_frequency_hz * tau).atan() / (PI / 2.0);
        let components = (0..count)
            .map(|_| {
                let u: f64 = rng.random::<f64>() * u_max;
                let omega = (u * PI / 2.0).tan() / tau;
                (amplitude, omega, rng.random::<f64>() * TAU)
            })
            .collect();
        SpectralProcess { components }
    }

    /// Value, first and second time derivative at `t_s` (s).
    pub fn eval(&self, t_s: f64) -> [f64; 3] {
        self.components.iter().fold([0.0; 3], |[x, v, a], &(amp, omega, phase)| {
            let (s, c) = (omega * t_s + phase).sin_cos();
            [x + amp * c, v - amp * omega * s, a - amp * omega * omega * c]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_keyed_by_seed_owner_and_purpose() {
        let first = |seed, owner, purpose| stream(seed, owner, purpose).random::<u64>();
        assert_eq!(first(1, "b", "wind"), first(1, "b", "wind"));
        assert_ne!(first(1, "b", "wind"), first(2, "b", "wind"));
        assert_ne!(first(1, "b", "wind"), first(1, "a", "wind"));
        assert_ne!(first(1, "b", "wind"), first(1, "b", "loss"));
    }

    #[test]
    fn spectral_process_has_its_configured_rms() {
        // The sample rms over a long time, averaged over many realisations, is rms; 2 % over
        // 200 realisations of 16 components is a loose bound (one realisation varies by ~25 %).
        let mut rng = stream(7, "test", "spectral");
        let mut sum_sq = 0.0;
        let mut n = 0.0;
        for _ in 0..200 {
            let p = SpectralProcess::new(&mut rng, 0.2, 3.0, 0.5, 16);
            for k in 0..2000 {
                sum_sq += p.eval(k as f64 * 0.5)[0].powi(2);
                n += 1.0;
            }
        }
        let rms = (sum_sq / n).sqrt();
        assert!((rms - 0.2).abs() < 0.2 * 0.02, "rms {rms}");
    }

    #[test]
    fn spectral_derivatives_match_finite_differences() {
        let p = SpectralProcess::new(&mut stream(3, "test", "derivative"), 0.3, 2.0, 0.5, 8);
        let h = 1e-4;
        let [x0, v0, a0] = p.eval(10.0);
        let [xp, vp, _] = p.eval(10.0 + h);
        let [xm, vm, _] = p.eval(10.0 - h);
        assert!(((xp - xm) / (2.0 * h) - v0).abs() < 1e-6, "{x0}");
        assert!(((vp - vm) / (2.0 * h) - a0).abs() < 1e-6);
    }
}
