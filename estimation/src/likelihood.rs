//! Likelihood-ratio spot detection (paper §III-E): Λ(X) = p(X|H1)/p(X|H0) ≷ η.
//!
//! H1: the owner is at the hypothesised location; H0: it is not. The paper's four cases are
//! one [`Hypotheses`] pair per device over either a [`Gaussian`] of RSSI (dBm) or a
//! [`Gaussian2`] of [RSSI dBm, phase range m], and the product over devices
//! ([`log_ratio_product`]). Everything is in log space so four small densities do not
//! underflow; the decision compares ln Λ with ln η.

/// Why a density could not be fitted from calibration samples.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("need at least {needed} calibration samples, got {got}")]
    TooFewSamples { needed: usize, got: usize },
    #[error("calibration samples have (near) zero variance or are collinear")]
    Degenerate,
}

/// A probability density of one observation.
pub trait Density {
    type Observation;
    /// ln p(x).
    fn log_pdf(&self, x: &Self::Observation) -> f64;
}

/// A univariate Gaussian, here of RSSI in dBm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian {
    pub mean: f64,
    pub variance: f64,
}

impl Gaussian {
    /// Sample mean and unbiased variance.
    pub fn fit(samples: &[f64]) -> Result<Self, FitError> {
        if samples.len() < 2 {
            return Err(FitError::TooFewSamples { needed: 2, got: samples.len() });
        }
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let variance = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        if variance.is_nan() || variance <= f64::EPSILON {
            return Err(FitError::Degenerate);
        }
        Ok(Self { mean, variance })
    }
}

impl Density for Gaussian {
    type Observation = f64;
    fn log_pdf(&self, x: &f64) -> f64 {
        -0.5 * ((x - self.mean).powi(2) / self.variance + (std::f64::consts::TAU * self.variance).ln())
    }
}

/// A bivariate Gaussian of x = [r (dBm), d (m)].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian2 {
    pub mean: [f64; 2],
    /// [[dBm², dBm·m], [dBm·m, m²]].
    pub covariance: [[f64; 2]; 2],
}

impl Gaussian2 {
    /// Sample mean and unbiased covariance.
    pub fn fit(samples: &[[f64; 2]]) -> Result<Self, FitError> {
        if samples.len() < 3 {
            return Err(FitError::TooFewSamples { needed: 3, got: samples.len() });
        }
        let n = samples.len() as f64;
        let mean = [0, 1].map(|k| samples.iter().map(|x| x[k]).sum::<f64>() / n);
        let cov = |i: usize, j: usize| {
            samples.iter().map(|x| (x[i] - mean[i]) * (x[j] - mean[j])).sum::<f64>() / (n - 1.0)
        };
        let covariance = [[cov(0, 0), cov(0, 1)], [cov(0, 1), cov(1, 1)]];
        let fitted = Self { mean, covariance };
        let det = fitted.determinant();
        if det.is_nan() || det <= f64::EPSILON * covariance[0][0] * covariance[1][1] {
            return Err(FitError::Degenerate);
        }
        Ok(fitted)
    }

    fn determinant(&self) -> f64 {
        let c = &self.covariance;
        c[0][0] * c[1][1] - c[0][1] * c[1][0]
    }
}

impl Density for Gaussian2 {
    type Observation = [f64; 2];
    fn log_pdf(&self, x: &[f64; 2]) -> f64 {
        let c = &self.covariance;
        let det = self.determinant();
        let (u, v) = (x[0] - self.mean[0], x[1] - self.mean[1]);
        // Mahalanobis distance with the closed-form 2×2 inverse.
        let mahalanobis = (c[1][1] * u * u - 2.0 * c[0][1] * u * v + c[0][0] * v * v) / det;
        -0.5 * mahalanobis - (std::f64::consts::TAU * det.sqrt()).ln()
    }
}

/// The densities of one device's observation under H1 and H0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypotheses<D> {
    pub present: D,
    pub absent: D,
}

impl<D: Density> Hypotheses<D> {
    /// Fits both hypotheses from calibration samples taken with the owner at (H1) and away
    /// from (H0) the hypothesised location.
    pub fn fit(
        present: &[D::Observation],
        absent: &[D::Observation],
        fit: impl Fn(&[D::Observation]) -> Result<D, FitError>,
    ) -> Result<Self, FitError> {
        Ok(Self { present: fit(present)?, absent: fit(absent)? })
    }

    /// ln Λ(x) = ln p(x|H1) − ln p(x|H0): cases 1 (RSSI) and 3 (joint [r, d]) of the paper.
    pub fn log_ratio(&self, x: &D::Observation) -> f64 {
        self.present.log_pdf(x) - self.absent.log_pdf(x)
    }
}

/// ln Π_k Λ_k(x_k): cases 2 (four RSSIs) and 4 (four joint) of the paper. Devices pair up with
/// observations in order; a device without an observation is left out of the product.
pub fn log_ratio_product<D: Density>(
    devices: &[Hypotheses<D>],
    observations: &[Option<D::Observation>],
) -> f64 {
    devices.iter().zip(observations).filter_map(|(h, x)| x.as_ref().map(|x| h.log_ratio(x))).sum()
}

/// Λ ≷ η: H1 (spot where hypothesised) when ln Λ > ln η.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detector {
    /// Threshold η (dimensionless, > 0); 1 is the maximum-likelihood decision.
    pub threshold: f64,
}

impl Default for Detector {
    fn default() -> Self {
        Self { threshold: 1.0 }
    }
}

impl Detector {
    pub fn decide(&self, log_ratio: f64) -> bool {
        log_ratio > self.threshold.ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_rssi_ratio_by_hand() {
        // H1: N(−50, 4), H0: N(−60, 4). At r = −52: ln Λ = −(4/8) + (64/8) = 7.5 (same σ, the
        // normalisations cancel).
        let h = Hypotheses {
            present: Gaussian { mean: -50.0, variance: 4.0 },
            absent: Gaussian { mean: -60.0, variance: 4.0 },
        };
        assert!((h.log_ratio(&-52.0) - 7.5).abs() < 1e-12);
        assert!(Detector::default().decide(7.5));
        assert!(!Detector { threshold: 3000.0 }.decide(7.5), "ln 3000 = 8.01 > 7.5");
    }

    #[test]
    fn product_over_devices_adds_log_ratios_and_skips_missing_devices() {
        let h = Hypotheses {
            present: Gaussian { mean: -50.0, variance: 4.0 },
            absent: Gaussian { mean: -60.0, variance: 4.0 },
        };
        let devices = [h; 4];
        let all = log_ratio_product(&devices, &[Some(-52.0), Some(-52.0), Some(-52.0), Some(-52.0)]);
        assert!((all - 30.0).abs() < 1e-12, "4 × 7.5");
        let some = log_ratio_product(&devices, &[Some(-52.0), None, Some(-52.0), None]);
        assert!((some - 15.0).abs() < 1e-12);
    }

    #[test]
    fn joint_ratio_by_hand() {
        // Identity covariances, H1 mean [−50, 5], H0 mean [−60, 20], x = [−51, 6]:
        // ln Λ = −½(1 + 1) + ½(81 + 196) = 137.5.
        let identity = [[1.0, 0.0], [0.0, 1.0]];
        let h = Hypotheses {
            present: Gaussian2 { mean: [-50.0, 5.0], covariance: identity },
            absent: Gaussian2 { mean: [-60.0, 20.0], covariance: identity },
        };
        assert!((h.log_ratio(&[-51.0, 6.0]) - 137.5).abs() < 1e-9);
        // The density itself: ln p at the mean = −ln(2π·√det) = −ln 2π.
        assert!((h.present.log_pdf(&[-50.0, 5.0]) + std::f64::consts::TAU.ln()).abs() < 1e-12);
    }

    #[test]
    fn fits_recover_calibration_statistics() {
        let g = Gaussian::fit(&[-50.0, -52.0, -54.0]).unwrap();
        assert_eq!((g.mean, g.variance), (-52.0, 4.0));
        let joint = [[-50.0, 5.0], [-52.0, 6.0], [-54.0, 8.0], [-52.0, 5.0]];
        let g2 = Gaussian2::fit(&joint).unwrap();
        assert_eq!(g2.mean, [-52.0, 6.0]);
        // cov(r, d) = ((2)(−1) + 0 + (−2)(2) + 0)/3 = −2.
        assert!((g2.covariance[0][1] + 2.0).abs() < 1e-12);
        assert_eq!(Gaussian::fit(&[1.0]), Err(FitError::TooFewSamples { needed: 2, got: 1 }));
        assert_eq!(Gaussian2::fit(&[[1.0, 2.0], [2.0, 4.0], [3.0, 6.0]]), Err(FitError::Degenerate));
        let fitted = Hypotheses::<Gaussian>::fit(&[-50.0, -52.0], &[-60.0, -63.0], Gaussian::fit).unwrap();
        assert!(fitted.log_ratio(&-51.0) > 0.0);
    }
}
