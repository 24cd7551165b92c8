//! Full-covariance multivariate Gaussian: fitting, density, sampling and KL divergence.
//!
//! The lower Cholesky factor and log-determinant are cached at construction so that
//! every density evaluation is one triangular solve.

use nalgebra::{Cholesky, DMatrix, DVector, DVectorView};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// ln(2 pi), the per-dimension constant of the Gaussian normaliser.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Relative tolerance for accepting a covariance as symmetric (rounding noise from files).
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// What was wrong with data or parameters handed to a density model.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DensityError {
    #[error("no data points were given")]
    Empty,
    #[error("at least {needed} data points are needed, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    #[error("expected dimension {expected}, found {found}")]
    Dimension { expected: usize, found: usize },
    #[error("points have dimension zero")]
    ZeroDimension,
    #[error("data point {point} has a NaN or infinite value")]
    NonFinite { point: usize },
    #[error("the {0} has a NaN or infinite value")]
    NonFiniteParameter(&'static str),
    #[error("covariance is not symmetric at entry ({row}, {col})")]
    NotSymmetric { row: usize, col: usize },
    #[error("covariance matrix is not positive definite")]
    NotPositiveDefinite,
    #[error("a mixture needs at least one component")]
    NoComponents,
    #[error("bad weights: {0}")]
    BadWeights(String),
    #[error("bad options: {0}")]
    BadOptions(String),
}

/// Multivariate normal distribution N(mean, cov) with a positive-definite covariance.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "GaussianData", into = "GaussianData")]
pub struct Gaussian {
    mean: DVector<f64>,
    cov: DMatrix<f64>,
    /// Lower Cholesky factor L with cov = L L^T.
    chol: DMatrix<f64>,
    /// ln det(cov).
    log_det: f64,
}

/// Plain serialised form; converting back re-validates so a corrupt file cannot build a model.
#[derive(Serialize, Deserialize)]
struct GaussianData {
    mean: Vec<f64>,
    cov: Vec<Vec<f64>>,
}

impl From<Gaussian> for GaussianData {
    fn from(g: Gaussian) -> Self {
        let cov = g
            .cov
            .row_iter()
            .map(|row| row.iter().copied().collect())
            .collect();
        GaussianData {
            mean: g.mean.iter().copied().collect(),
            cov,
        }
    }
}

impl TryFrom<GaussianData> for Gaussian {
    type Error = DensityError;

    fn try_from(data: GaussianData) -> Result<Self, DensityError> {
        let d = data.mean.len();
        if data.cov.len() != d {
            return Err(DensityError::Dimension {
                expected: d,
                found: data.cov.len(),
            });
        }
        if let Some(row) = data.cov.iter().find(|row| row.len() != d) {
            return Err(DensityError::Dimension {
                expected: d,
                found: row.len(),
            });
        }
        let cov = DMatrix::from_fn(d, d, |i, j| data.cov[i][j]);
        Gaussian::new(DVector::from_vec(data.mean), cov)
    }
}

impl Gaussian {
    /// Validates (finite, square, symmetric, positive definite) and caches the factorisation.
    /// The covariance is symmetrised exactly so that tiny asymmetries cannot leak into results.
    pub fn new(mean: DVector<f64>, cov: DMatrix<f64>) -> Result<Self, DensityError> {
        let d = mean.len();
        if d == 0 {
            return Err(DensityError::ZeroDimension);
        }
        for found in [cov.nrows(), cov.ncols()] {
            if found != d {
                return Err(DensityError::Dimension { expected: d, found });
            }
        }
        if mean.iter().any(|v| !v.is_finite()) {
            return Err(DensityError::NonFiniteParameter("mean"));
        }
        if cov.iter().any(|v| !v.is_finite()) {
            return Err(DensityError::NonFiniteParameter("covariance"));
        }
        let scale = cov.amax();
        for row in 0..d {
            for col in row + 1..d {
                if (cov[(row, col)] - cov[(col, row)]).abs() > SYMMETRY_TOLERANCE * scale {
                    return Err(DensityError::NotSymmetric { row, col });
                }
            }
        }
        let cov = (&cov + cov.transpose()) * 0.5;
        let chol = Cholesky::new(cov.clone())
            .ok_or(DensityError::NotPositiveDefinite)?
            .l();
        let log_det = 2.0 * chol.diagonal().iter().map(|v| v.ln()).sum::<f64>();
        if !log_det.is_finite() {
            return Err(DensityError::NotPositiveDefinite);
        }
        Ok(Gaussian {
            mean,
            cov,
            chol,
            log_det,
        })
    }

    /// Maximum likelihood (divide by n) plus `reg` on the diagonal.
    pub fn fit(data: &[DVector<f64>], reg: f64) -> Result<Self, DensityError> {
        if data.len() < 2 {
            check_points(data)?;
            return Err(DensityError::TooFewPoints {
                needed: 2,
                got: data.len(),
            });
        }
        Self::fit_weighted(data, &vec![1.0; data.len()], reg)
    }

    /// Weighted maximum likelihood (weights >= 0, not all zero; normalised internally) plus `reg`.
    pub fn fit_weighted(
        data: &[DVector<f64>],
        weights: &[f64],
        reg: f64,
    ) -> Result<Self, DensityError> {
        let d = check_points(data)?;
        check_regularization(reg)?;
        let total = check_weights(weights, data.len(), "points")?;
        if !(total > 0.0 && total.is_finite()) {
            return Err(DensityError::BadWeights(format!(
                "weights sum to {total}; need a finite positive sum"
            )));
        }
        let normalised: Vec<f64> = weights.iter().map(|w| w / total).collect();
        let x = points_matrix(data, d);
        let mut work = DMatrix::zeros(data.len(), d);
        weighted_ml(&x, &normalised, reg, &mut work)
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    pub fn mean(&self) -> &DVector<f64> {
        &self.mean
    }

    pub fn cov(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// Lower Cholesky factor of the covariance (for batched density evaluation).
    pub(crate) fn chol_lower(&self) -> &DMatrix<f64> {
        &self.chol
    }

    /// ln of the normalising constant, -(d ln 2 pi + ln det cov) / 2.
    pub(crate) fn log_normalizer(&self) -> f64 {
        -0.5 * (self.dim() as f64 * LN_2PI + self.log_det)
    }

    /// Log density; NaN if `x` has the wrong dimension.
    pub fn log_pdf(&self, x: &DVector<f64>) -> f64 {
        self.log_normalizer() - 0.5 * self.mahalanobis_sq(x)
    }

    /// (x - mean)^T cov^-1 (x - mean); NaN if `x` has the wrong dimension.
    pub fn mahalanobis_sq(&self, x: &DVector<f64>) -> f64 {
        if x.len() != self.dim() {
            return f64::NAN;
        }
        let mut z = x - &self.mean;
        self.chol.solve_lower_triangular_unchecked_mut(&mut z);
        z.norm_squared()
    }

    /// One draw: mean + L z with z standard normal.
    pub fn sample<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        let z = DVector::from_fn(self.dim(), |_, _| {
            <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng)
        });
        &self.mean + &self.chol * z
    }

    /// KL(self || other); NaN if the dimensions differ.
    pub fn kl_divergence(&self, other: &Gaussian) -> f64 {
        if self.dim() != other.dim() {
            return f64::NAN;
        }
        // tr(S1^-1 S0) = ||L1^-1 L0||_F^2.
        let trace = other
            .chol
            .solve_lower_triangular_unchecked(&self.chol)
            .norm_squared();
        let mahalanobis = other.mahalanobis_sq(&self.mean);
        0.5 * (trace + mahalanobis - self.dim() as f64 + other.log_det - self.log_det)
    }
}

/// One finite, non-negative weight per item (`items` names them in the message); their sum.
pub(crate) fn check_weights(weights: &[f64], n: usize, items: &str) -> Result<f64, DensityError> {
    if weights.len() != n {
        return Err(DensityError::BadWeights(format!(
            "{} weights for {n} {items}",
            weights.len()
        )));
    }
    if let Some((i, w)) = weights
        .iter()
        .enumerate()
        .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
    {
        return Err(DensityError::BadWeights(format!(
            "weight {i} is {w}; weights must be finite and non-negative"
        )));
    }
    Ok(weights.iter().sum())
}

/// Stable ln(sum exp(x_i)); -inf for an empty slice or all -inf, NaN if any entry is NaN.
pub fn log_sum_exp(xs: &[f64]) -> f64 {
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if xs.iter().any(|x| x.is_nan()) {
        return f64::NAN;
    }
    if max.is_infinite() {
        return max;
    }
    max + xs.iter().map(|x| (x - max).exp()).sum::<f64>().ln()
}

/// Checks that a point set is non-empty, of one non-zero dimension and finite; returns the dimension.
pub(crate) fn check_points(data: &[DVector<f64>]) -> Result<usize, DensityError> {
    let d = data.first().ok_or(DensityError::Empty)?.len();
    if d == 0 {
        return Err(DensityError::ZeroDimension);
    }
    for (point, x) in data.iter().enumerate() {
        if x.len() != d {
            return Err(DensityError::Dimension {
                expected: d,
                found: x.len(),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(DensityError::NonFinite { point });
        }
    }
    Ok(d)
}

/// A covariance regulariser must be a finite non-negative diagonal load.
pub(crate) fn check_regularization(reg: f64) -> Result<(), DensityError> {
    if reg.is_finite() && reg >= 0.0 {
        Ok(())
    } else {
        Err(DensityError::BadOptions(format!(
            "regularization must be finite and non-negative, got {reg}"
        )))
    }
}

/// Points as the rows of an n x d matrix, so that each coordinate is a contiguous column.
pub(crate) fn points_matrix(data: &[DVector<f64>], d: usize) -> DMatrix<f64> {
    DMatrix::from_fn(data.len(), d, |i, a| data[i][a])
}

/// Weighted ML Gaussian of the rows of `x` with weights summing to one, plus `reg` on the
/// diagonal. `work` (same shape as `x`) is scratch space so repeated fits do not allocate per point.
pub(crate) fn weighted_ml(
    x: &DMatrix<f64>,
    weights: &[f64],
    reg: f64,
    work: &mut DMatrix<f64>,
) -> Result<Gaussian, DensityError> {
    let mean = x.tr_mul(&DVectorView::from_slice(weights, weights.len()));
    for (a, mut col) in work.column_iter_mut().enumerate() {
        let mu = mean[a];
        for ((out, v), w) in col.iter_mut().zip(x.column(a).iter()).zip(weights) {
            *out = w.sqrt() * (v - mu);
        }
    }
    // W^T W through gemm (blocked matrixmultiply kernel), much faster than d^2 dot products.
    let mut cov = DMatrix::zeros(x.ncols(), x.ncols());
    cov.gemm(1.0, &work.transpose(), work, 0.0);
    for a in 0..cov.nrows() {
        cov[(a, a)] += reg;
    }
    Gaussian::new(mean, cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn v(xs: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(xs)
    }

    fn cov2() -> Gaussian {
        Gaussian::new(
            v(&[1.0, -1.0]),
            DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
        )
        .expect("valid Gaussian")
    }

    #[test]
    fn standard_normal_log_pdf_at_zero() {
        let g = Gaussian::new(v(&[0.0]), DMatrix::identity(1, 1)).expect("valid");
        assert!((g.log_pdf(&v(&[0.0])) - (-0.918_938_533_204_673)).abs() < 1e-14);
        // ln N(2; 0, 1) = -0.918938... - 2.
        assert!((g.log_pdf(&v(&[2.0])) - (-2.918_938_533_204_673)).abs() < 1e-14);
    }

    #[test]
    fn two_d_log_pdf_matches_hand_computation() {
        // det = 2*1 - 0.25 = 1.75; inverse = [[1, -0.5], [-0.5, 2]] / 1.75.
        let g = cov2();
        let x = v(&[2.0, 0.0]); // x - mean = (1, 1)
        let maha = (1.0 - 0.5 - 0.5 + 2.0) / 1.75;
        assert!((g.mahalanobis_sq(&x) - maha).abs() < 1e-14);
        let expected = -LN_2PI - 0.5 * 1.75f64.ln() - 0.5 * maha;
        assert!((g.log_pdf(&x) - expected).abs() < 1e-14);
        assert!(g.log_pdf(&v(&[1.0])).is_nan());
    }

    #[test]
    fn fit_recovers_known_gaussian() {
        let truth = cov2();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let data: Vec<_> = (0..n).map(|_| truth.sample(&mut rng)).collect();
        let fit = Gaussian::fit(&data, 0.0).expect("fit");
        // Standard errors: mean sqrt(2/n) ~ 0.01, covariance entries ~ 0.02; allow ~5 sigma.
        assert!((fit.mean() - truth.mean()).amax() < 0.05);
        assert!((fit.cov() - truth.cov()).amax() < 0.1);
    }

    #[test]
    fn fit_divides_by_n_and_adds_regularization() {
        let data = [v(&[0.0]), v(&[2.0])];
        let fit = Gaussian::fit(&data, 0.25).expect("fit");
        assert_eq!(fit.mean()[0], 1.0);
        assert!((fit.cov()[(0, 0)] - 1.25).abs() < 1e-15);
    }

    #[test]
    fn fit_weighted_zero_weights_and_duplicates() {
        let chosen = [v(&[0.0, 1.0]), v(&[2.0, 3.0]), v(&[1.0, -1.0])];
        let mut data = chosen.to_vec();
        data.extend([v(&[100.0, -50.0]), v(&[7.0, 7.0])]);
        let a = Gaussian::fit(&chosen, 1e-3).expect("fit");
        let b = Gaussian::fit_weighted(&data, &[1.0, 1.0, 1.0, 0.0, 0.0], 1e-3).expect("fit");
        assert!((a.mean() - b.mean()).amax() < 1e-12);
        assert!((a.cov() - b.cov()).amax() < 1e-12);
        // Weight 2 on a point equals listing it twice.
        let dup = [chosen[0].clone(), chosen[0].clone(), chosen[1].clone()];
        let c = Gaussian::fit(&dup, 0.01).expect("fit");
        let d = Gaussian::fit_weighted(&chosen[..2], &[2.0, 1.0], 0.01).expect("fit");
        assert!((d.mean() - v(&[2.0 / 3.0, 5.0 / 3.0])).amax() < 1e-15);
        assert!((c.mean() - d.mean()).amax() < 1e-12);
        assert!((c.cov() - d.cov()).amax() < 1e-12);
    }

    #[test]
    fn kl_divergence_known_values() {
        let g = cov2();
        assert!(g.kl_divergence(&g).abs() < 1e-12);
        // KL(N(1, 4) || N(0, 1)) = ln(1/2) + (4 + 1)/2 - 1/2 = 2 - ln 2.
        let p = Gaussian::new(v(&[1.0]), DMatrix::from_element(1, 1, 4.0)).expect("valid");
        let q = Gaussian::new(v(&[0.0]), DMatrix::identity(1, 1)).expect("valid");
        assert!((p.kl_divergence(&q) - (2.0 - 2f64.ln())).abs() < 1e-14);
        // KL(N(0,1) || N(1,4)) = ln 2 + (1 + 1)/8 - 1/2.
        assert!((q.kl_divergence(&p) - (2f64.ln() + 0.25 - 0.5)).abs() < 1e-14);
    }

    #[test]
    fn sample_moments_match() {
        let g = cov2();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000.0;
        let mut mean = DVector::zeros(2);
        for _ in 0..20_000 {
            mean += g.sample(&mut rng) / n;
        }
        assert!((mean - g.mean()).amax() < 0.05);
    }

    #[test]
    fn errors_name_the_problem() {
        let nan = [v(&[0.0, 1.0]), v(&[1.0, 2.0]), v(&[f64::NAN, 0.0])];
        let err = Gaussian::fit(&nan, 0.0).unwrap_err();
        assert_eq!(err, DensityError::NonFinite { point: 2 });
        assert_eq!(err.to_string(), "data point 2 has a NaN or infinite value");
        assert_eq!(
            Gaussian::fit(&[v(&[1.0])], 0.0).unwrap_err(),
            DensityError::TooFewPoints { needed: 2, got: 1 }
        );
        assert_eq!(Gaussian::fit(&[], 0.0).unwrap_err(), DensityError::Empty);
        assert_eq!(
            Gaussian::fit(&[v(&[1.0, 2.0]), v(&[1.0])], 0.0).unwrap_err(),
            DensityError::Dimension {
                expected: 2,
                found: 1
            }
        );
        // Identical points with no regularisation: singular covariance.
        assert_eq!(
            Gaussian::fit(&[v(&[1.0]), v(&[1.0])], 0.0).unwrap_err(),
            DensityError::NotPositiveDefinite
        );
        assert!(matches!(
            Gaussian::fit_weighted(&[v(&[1.0]), v(&[2.0])], &[0.0, 0.0], 1.0),
            Err(DensityError::BadWeights(_))
        ));
        assert!(matches!(
            Gaussian::fit_weighted(&[v(&[1.0]), v(&[2.0])], &[1.0, -1.0], 1.0),
            Err(DensityError::BadWeights(_))
        ));
        assert!(matches!(
            Gaussian::fit(&[v(&[1.0]), v(&[2.0])], -1.0),
            Err(DensityError::BadOptions(_))
        ));
    }

    #[test]
    fn serde_round_trip_and_validation() {
        let g = Gaussian::new(
            v(&[0.25, -1.5]),
            DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
        )
        .expect("valid");
        let json = serde_json::to_string(&g).expect("serialise");
        assert_eq!(json, r#"{"mean":[0.25,-1.5],"cov":[[2.0,0.5],[0.5,1.0]]}"#);
        let back: Gaussian = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back.mean(), g.mean());
        assert_eq!(back.cov(), g.cov());
        let x = v(&[0.3, 0.7]);
        assert_eq!(back.log_pdf(&x), g.log_pdf(&x));

        let not_pd = r#"{"mean":[0.0,0.0],"cov":[[1.0,2.0],[2.0,1.0]]}"#;
        let err = serde_json::from_str::<Gaussian>(not_pd).unwrap_err();
        assert!(err.to_string().contains("not positive definite"), "{err}");
        let ragged = r#"{"mean":[0.0,0.0],"cov":[[1.0,0.0],[0.0]]}"#;
        assert!(serde_json::from_str::<Gaussian>(ragged).is_err());
        let asym = r#"{"mean":[0.0,0.0],"cov":[[1.0,0.1],[0.0,1.0]]}"#;
        let err = serde_json::from_str::<Gaussian>(asym).unwrap_err();
        assert!(err.to_string().contains("not symmetric"), "{err}");
    }

    #[test]
    fn log_sum_exp_is_stable() {
        assert!((log_sum_exp(&[1000.0, 1000.0]) - (1000.0 + 2f64.ln())).abs() < 1e-12);
        assert!((log_sum_exp(&[-1000.0, -1000.0]) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY, 0.0]), 0.0);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY; 3]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert!(log_sum_exp(&[0.0, f64::NAN]).is_nan());
    }
}
