//! Gaussian mixture model fitted by expectation-maximisation, with BIC model selection.
//!
//! Restarts run in parallel, each from its own seed drawn serially from the caller's rng,
//! so a fit depends only on that rng and not on the rayon thread count.

use crate::method::gaussian::{
    DensityError, Gaussian, check_points, check_regularization, check_weights, log_sum_exp,
    points_matrix, weighted_ml,
};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Responsibility mass (in points) below which a component counts as having lost its data.
const MIN_MASS: f64 = 1e-8;

/// Tolerance on the sum of mixture weights (rounding in files and in EM).
const WEIGHT_SUM_TOLERANCE: f64 = 1e-6;

/// Settings for [`Gmm::fit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmOptions {
    pub components: usize,
    pub restarts: usize,
    pub max_iterations: usize,
    /// Convergence threshold on the change of mean log-likelihood per point.
    pub tolerance: f64,
    /// Added to every covariance diagonal to keep components from collapsing.
    pub regularization: f64,
}

impl Default for EmOptions {
    fn default() -> Self {
        EmOptions {
            components: 1,
            restarts: 5,
            max_iterations: 200,
            tolerance: 1e-6,
            regularization: 1e-6,
        }
    }
}

impl EmOptions {
    fn validate(&self) -> Result<(), DensityError> {
        let bad = |msg: &str| Err(DensityError::BadOptions(msg.to_string()));
        if self.components == 0 {
            return bad("components must be at least 1");
        }
        if self.restarts == 0 {
            return bad("restarts must be at least 1");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1");
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad("tolerance must be finite and non-negative");
        }
        check_regularization(self.regularization)
    }
}

/// Mixture sum_k w_k N(mean_k, cov_k).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "GmmData", into = "GmmData")]
pub struct Gmm {
    weights: Vec<f64>,
    components: Vec<Gaussian>,
    /// ln w_k, cached for density evaluation.
    log_weights: Vec<f64>,
}

/// Plain serialised form; converting back re-validates.
#[derive(Serialize, Deserialize)]
struct GmmData {
    weights: Vec<f64>,
    components: Vec<Gaussian>,
}

impl From<Gmm> for GmmData {
    fn from(g: Gmm) -> Self {
        GmmData {
            weights: g.weights,
            components: g.components,
        }
    }
}

impl TryFrom<GmmData> for Gmm {
    type Error = DensityError;

    fn try_from(data: GmmData) -> Result<Self, DensityError> {
        Gmm::new(data.weights, data.components)
    }
}

impl Gmm {
    /// Validates: at least one component, one weight per component, weights finite, >= 0 and
    /// summing to 1 (within 1e-6), all components of one dimension.
    pub fn new(weights: Vec<f64>, components: Vec<Gaussian>) -> Result<Self, DensityError> {
        let d = components.first().ok_or(DensityError::NoComponents)?.dim();
        let total = check_weights(&weights, components.len(), "components")?;
        if (total - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
            return Err(DensityError::BadWeights(format!(
                "weights sum to {total}, not 1"
            )));
        }
        if let Some(c) = components.iter().find(|c| c.dim() != d) {
            return Err(DensityError::Dimension {
                expected: d,
                found: c.dim(),
            });
        }
        let log_weights = weights.iter().map(|w| w.ln()).collect();
        Ok(Gmm {
            weights,
            components,
            log_weights,
        })
    }

    /// k-means++ initialisation, then EM; the best of `restarts` runs by log-likelihood.
    /// Restarts run in parallel (rayon), each with its own ChaCha8Rng seeded from a value drawn
    /// serially from `rng`, so the result does not depend on the thread count. Components that
    /// lose all their points are re-seeded at the worst-explained point.
    pub fn fit<R: Rng + ?Sized>(
        data: &[DVector<f64>],
        opts: &EmOptions,
        rng: &mut R,
    ) -> Result<Self, DensityError> {
        opts.validate()?;
        let d = check_points(data)?;
        if data.len() < opts.components {
            return Err(DensityError::TooFewPoints {
                needed: opts.components,
                got: data.len(),
            });
        }
        let x = points_matrix(data, d);
        let n = data.len();
        let mut work = DMatrix::zeros(n, d);
        let global = weighted_ml(&x, &vec![1.0 / n as f64; n], opts.regularization, &mut work)?;
        let seeds: Vec<u64> = (0..opts.restarts).map(|_| rng.random()).collect();
        let runs: Vec<Result<(Gmm, f64), DensityError>> = seeds
            .par_iter()
            .map(|&seed| Em::new(&x, opts, &global).run(seed))
            .collect();
        let mut best: Option<(Gmm, f64)> = None;
        let mut first_error = None;
        for run in runs {
            match run {
                Ok((model, ll)) => {
                    if best.as_ref().is_none_or(|(_, best_ll)| ll > *best_ll) {
                        best = Some((model, ll));
                    }
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        match (best, first_error) {
            (Some((model, _)), _) => Ok(model),
            (None, Some(e)) => Err(e),
            (None, None) => Err(DensityError::BadOptions("no EM run completed".into())),
        }
    }

    /// Fits 1..=max_components (capped at the number of points) and keeps the lowest BIC;
    /// returns the model and the BIC of every k tried (index 0 is k = 1).
    pub fn fit_bic<R: Rng + ?Sized>(
        data: &[DVector<f64>],
        max_components: usize,
        opts: &EmOptions,
        rng: &mut R,
    ) -> Result<(Self, Vec<f64>), DensityError> {
        if max_components == 0 {
            return Err(DensityError::BadOptions(
                "max_components must be at least 1".into(),
            ));
        }
        check_points(data)?;
        let mut best: Option<(Gmm, f64)> = None;
        let mut bics = Vec::new();
        for components in 1..=max_components.min(data.len()) {
            let k_opts = EmOptions {
                components,
                ..opts.clone()
            };
            let model = Gmm::fit(data, &k_opts, rng)?;
            let bic = model.bic(data);
            bics.push(bic);
            if best.as_ref().is_none_or(|(_, best_bic)| bic < *best_bic) {
                best = Some((model, bic));
            }
        }
        let (model, _) = best.ok_or(DensityError::Empty)?;
        Ok((model, bics))
    }

    pub fn len(&self) -> usize {
        self.components.len()
    }

    /// Always false: a mixture has at least one component.
    pub fn is_empty(&self) -> bool {
        self.components.is_empty()
    }

    pub fn dim(&self) -> usize {
        self.components[0].dim()
    }

    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    pub fn components(&self) -> &[Gaussian] {
        &self.components
    }

    /// ln w_k + ln N_k(x) for every component.
    fn joint_log(&self, x: &DVector<f64>) -> Vec<f64> {
        self.components
            .iter()
            .zip(&self.log_weights)
            .map(|(c, lw)| lw + c.log_pdf(x))
            .collect()
    }

    /// Log density (log-sum-exp over components); NaN if `x` has the wrong dimension.
    pub fn log_pdf(&self, x: &DVector<f64>) -> f64 {
        log_sum_exp(&self.joint_log(x))
    }

    /// Responsibilities p(k | x), summing to 1.
    pub fn posterior(&self, x: &DVector<f64>) -> Vec<f64> {
        let joint = self.joint_log(x);
        let total = log_sum_exp(&joint);
        joint.iter().map(|l| (l - total).exp()).collect()
    }

    /// Most probable component (lowest index on ties).
    pub fn classify(&self, x: &DVector<f64>) -> usize {
        let joint = self.joint_log(x);
        let mut best = 0;
        for (k, l) in joint.iter().enumerate() {
            if *l > joint[best] {
                best = k;
            }
        }
        best
    }

    /// Total log-likelihood of `data`.
    pub fn log_likelihood(&self, data: &[DVector<f64>]) -> f64 {
        data.iter().map(|x| self.log_pdf(x)).sum()
    }

    /// -2 LL + p ln n with p = (k - 1) + k d + k d (d + 1) / 2 free parameters.
    pub fn bic(&self, data: &[DVector<f64>]) -> f64 {
        let k = self.len() as f64;
        let d = self.dim() as f64;
        let p = (k - 1.0) + k * d + k * d * (d + 1.0) / 2.0;
        -2.0 * self.log_likelihood(data) + p * (data.len() as f64).ln()
    }

    /// Draws a component by weight, then a point from it; returns both.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> (usize, DVector<f64>) {
        let chosen = draw_index(&self.weights, rng.random());
        (chosen, self.components[chosen].sample(rng))
    }
}

/// The index that `u` in [0, sum of `weights`) falls on when the weights are laid end to end.
fn draw_index(weights: &[f64], u: f64) -> usize {
    let mut cumulative = 0.0;
    for (k, w) in weights.iter().enumerate() {
        cumulative += w;
        if u < cumulative {
            return k;
        }
    }
    // Rounding can leave the cumulative sum just below u: the last index with positive weight.
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

/// One EM run with its scratch buffers, so iterations do not allocate per point.
struct Em<'a> {
    /// Data, n x d (points are rows).
    x: &'a DMatrix<f64>,
    opts: &'a EmOptions,
    /// ML Gaussian of all the data: initial and re-seed covariance.
    global: &'a Gaussian,
    /// Component-major: resp[j * n + i] = p(j | x_i) (log joint during the E-step).
    resp: Vec<f64>,
    /// ln p(x_i) under the current mixture.
    log_density: Vec<f64>,
    /// n x d scratch for centred (and weighted) data.
    centred: DMatrix<f64>,
    /// n x d scratch for whitened data.
    whitened: DMatrix<f64>,
    /// Per-point scratch over components.
    joint: Vec<f64>,
    /// Normalised responsibilities of one component.
    weights: Vec<f64>,
}

impl<'a> Em<'a> {
    fn new(x: &'a DMatrix<f64>, opts: &'a EmOptions, global: &'a Gaussian) -> Self {
        let (n, d) = x.shape();
        let k = opts.components;
        Em {
            x,
            opts,
            global,
            resp: vec![0.0; k * n],
            log_density: vec![0.0; n],
            centred: DMatrix::zeros(n, d),
            whitened: DMatrix::zeros(n, d),
            joint: vec![0.0; k],
            weights: vec![0.0; n],
        }
    }

    /// Returns the fitted mixture and its total log-likelihood.
    fn run(mut self, seed: u64) -> Result<(Gmm, f64), DensityError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let k = self.opts.components;
        let mut components = self
            .kmeans_pp(&mut rng)
            .into_iter()
            .map(|mean| Gaussian::new(mean, self.global.cov().clone()))
            .collect::<Result<Vec<_>, _>>()?;
        let mut weights = vec![1.0 / k as f64; k];
        let mut ll = self.e_step(&components, &weights);
        for _ in 0..self.opts.max_iterations {
            (components, weights) = self.m_step()?;
            let new_ll = self.e_step(&components, &weights);
            let converged = (new_ll - ll).abs() < self.opts.tolerance;
            ll = new_ll;
            if converged {
                break;
            }
        }
        let n = self.x.nrows() as f64;
        Ok((Gmm::new(weights, components)?, ll * n))
    }

    /// k-means++ seeding: each new centre is a data point drawn with probability proportional
    /// to its squared distance from the nearest centre so far.
    fn kmeans_pp(&self, rng: &mut ChaCha8Rng) -> Vec<DVector<f64>> {
        let n = self.x.nrows();
        let row = |i: usize| self.x.row(i).transpose();
        let mut centres = vec![row(rng.random_range(0..n))];
        let mut dist_sq: Vec<f64> = (0..n)
            .map(|i| (self.x.row(i) - centres[0].transpose()).norm_squared())
            .collect();
        while centres.len() < self.opts.components {
            let total: f64 = dist_sq.iter().sum();
            let pick = if total > 0.0 && total.is_finite() {
                draw_index(&dist_sq, rng.random::<f64>() * total)
            } else {
                // All points coincide with centres: any point is as good as another.
                rng.random_range(0..n)
            };
            let centre = row(pick);
            for (i, d) in dist_sq.iter_mut().enumerate() {
                *d = d.min((self.x.row(i) - centre.transpose()).norm_squared());
            }
            centres.push(centre);
        }
        centres
    }

    /// Fills responsibilities and per-point log densities; returns the mean log-likelihood.
    fn e_step(&mut self, components: &[Gaussian], weights: &[f64]) -> f64 {
        let n = self.x.nrows();
        let k = components.len();
        for (j, (c, w)) in components.iter().zip(weights).enumerate() {
            let mean = c.mean();
            for (a, mut col) in self.centred.column_iter_mut().enumerate() {
                col.copy_from(&self.x.column(a));
                col.add_scalar_mut(-mean[a]);
            }
            // Rows of centred * L^-T are the whitened points L^-1 (x_i - mean).
            let l_inv_t = c
                .chol_lower()
                .solve_lower_triangular_unchecked(&DMatrix::identity(mean.len(), mean.len()))
                .transpose();
            self.whitened.gemm(1.0, &self.centred, &l_inv_t, 0.0);
            let out = &mut self.resp[j * n..(j + 1) * n];
            out.fill(w.ln() + c.log_normalizer());
            for col in self.whitened.column_iter() {
                for (o, z) in out.iter_mut().zip(col.iter()) {
                    *o -= 0.5 * z * z;
                }
            }
        }
        let mut total = 0.0;
        for i in 0..n {
            for j in 0..k {
                self.joint[j] = self.resp[j * n + i];
            }
            let lse = log_sum_exp(&self.joint);
            self.log_density[i] = lse;
            total += lse;
            for j in 0..k {
                self.resp[j * n + i] = if lse.is_finite() {
                    (self.joint[j] - lse).exp()
                } else {
                    1.0 / k as f64
                };
            }
        }
        total / n as f64
    }

    /// New components and weights from the current responsibilities. A component with no
    /// mass, or whose covariance is singular, is re-seeded at the worst-explained point not
    /// yet used with the global covariance and a mass of one point.
    fn m_step(&mut self) -> Result<(Vec<Gaussian>, Vec<f64>), DensityError> {
        let n = self.x.nrows();
        let k = self.opts.components;
        let mut components = Vec::with_capacity(k);
        let mut masses = Vec::with_capacity(k);
        let mut reseeded: Vec<usize> = Vec::new();
        for j in 0..k {
            let r = &self.resp[j * n..(j + 1) * n];
            let mass: f64 = r.iter().sum();
            let fitted = if mass > MIN_MASS {
                for (w, ri) in self.weights.iter_mut().zip(r) {
                    *w = ri / mass;
                }
                weighted_ml(
                    self.x,
                    &self.weights,
                    self.opts.regularization,
                    &mut self.centred,
                )
                .ok()
            } else {
                None
            };
            match fitted {
                Some(c) => {
                    components.push(c);
                    masses.push(mass);
                }
                None => {
                    let worst = (0..n)
                        .filter(|i| !reseeded.contains(i))
                        .min_by(|a, b| self.log_density[*a].total_cmp(&self.log_density[*b]))
                        .unwrap_or(0);
                    reseeded.push(worst);
                    let mean = self.x.row(worst).transpose();
                    components.push(Gaussian::new(mean, self.global.cov().clone())?);
                    masses.push(1.0);
                }
            }
        }
        let total: f64 = masses.iter().sum();
        let weights = masses.iter().map(|m| m / total).collect();
        Ok((components, weights))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;

    fn v(xs: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(xs)
    }

    const MEANS: [[f64; 2]; 3] = [[0.0, 0.0], [6.0, 6.0], [-6.0, 6.0]];
    const WEIGHTS: [f64; 3] = [0.5, 0.3, 0.2];

    /// 1000 points: 500, 300, 200 from isotropic clusters of standard deviation 0.5.
    fn three_clusters(seed: u64) -> Vec<DVector<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut data = Vec::new();
        for (m, w) in MEANS.iter().zip(WEIGHTS) {
            let g = Gaussian::new(v(m), DMatrix::identity(2, 2) * 0.25).expect("valid");
            for _ in 0..(w * 1000.0) as usize {
                data.push(g.sample(&mut rng));
            }
        }
        data
    }

    fn opts(components: usize) -> EmOptions {
        EmOptions {
            components,
            ..EmOptions::default()
        }
    }

    fn assert_recovers_truth(model: &Gmm) {
        assert_eq!(model.len(), 3);
        for (m, w) in MEANS.iter().zip(WEIGHTS) {
            let truth = v(m);
            let j = (0..3)
                .min_by(|a, b| {
                    let da = (model.components()[*a].mean() - &truth).norm();
                    let db = (model.components()[*b].mean() - &truth).norm();
                    da.total_cmp(&db)
                })
                .expect("three components");
            assert!(
                (model.components()[j].mean() - &truth).amax() < 0.1,
                "mean {} vs {truth}",
                model.components()[j].mean()
            );
            assert!((model.weights()[j] - w).abs() < 0.05);
        }
    }

    #[test]
    fn em_recovers_three_clusters() {
        let data = three_clusters(3);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let model = Gmm::fit(&data, &opts(3), &mut rng).expect("fit");
        assert_recovers_truth(&model);
        assert!((model.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // Each fitted covariance is close to 0.25 I (standard error ~0.02 for 200 points).
        for c in model.components() {
            assert!((c.cov() - DMatrix::identity(2, 2) * 0.25).amax() < 0.08);
        }
        assert_eq!(
            model.classify(&v(&[6.2, 5.9])),
            model.classify(&v(&[5.8, 6.1]))
        );
        assert_ne!(
            model.classify(&v(&[6.0, 6.0])),
            model.classify(&v(&[0.0, 0.0]))
        );
    }

    #[test]
    fn bic_chooses_three() {
        let data = three_clusters(5);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (model, bics) = Gmm::fit_bic(&data, 5, &opts(1), &mut rng).expect("fit");
        assert_eq!(bics.len(), 5);
        let argmin = (0..5)
            .min_by(|a, b| bics[*a].total_cmp(&bics[*b]))
            .expect("five values");
        assert_eq!(argmin, 2, "{bics:?}");
        assert_recovers_truth(&model);
        assert_eq!(model.bic(&data), bics[2]);
    }

    #[test]
    fn fit_is_identical_across_thread_counts() {
        let data = three_clusters(9);
        let fit_with = |threads: usize| {
            crate::results::bench::on_threads(threads, || {
                let mut rng = ChaCha8Rng::seed_from_u64(42);
                let model = Gmm::fit(&data, &opts(4), &mut rng).expect("fit");
                serde_json::to_string(&model).expect("serialise")
            })
        };
        assert_eq!(fit_with(1), fit_with(2));
    }

    #[test]
    fn posterior_log_pdf_and_sampling_are_consistent() {
        let a = Gaussian::new(v(&[0.0]), DMatrix::identity(1, 1)).expect("valid");
        let b = Gaussian::new(v(&[2.0]), DMatrix::identity(1, 1)).expect("valid");
        let model = Gmm::new(vec![0.25, 0.75], vec![a.clone(), b.clone()]).expect("valid");
        let x = v(&[0.5]);
        let expected = (0.25 * a.log_pdf(&x).exp() + 0.75 * b.log_pdf(&x).exp()).ln();
        assert!((model.log_pdf(&x) - expected).abs() < 1e-14);
        let post = model.posterior(&x);
        assert!((post.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((post[0] - 0.25 * a.log_pdf(&x).exp() / expected.exp()).abs() < 1e-14);
        // Far in the tails the densities underflow, but log-sum-exp keeps the posterior exact.
        let far = v(&[-60.0]);
        let post = model.posterior(&far);
        assert!((post.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert_eq!(model.classify(&far), 0);
        assert!(model.log_pdf(&far).is_finite());
        // At x = 1 the components tie in density; the heavier weight wins.
        assert_eq!(model.classify(&v(&[1.0])), 1);
        let tie = Gmm::new(vec![0.5, 0.5], vec![a, b]).expect("valid");
        assert_eq!(tie.classify(&v(&[1.0])), 0);

        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let draws = 20_000;
        let ones = (0..draws).filter(|_| model.sample(&mut rng).0 == 1).count();
        // Binomial standard deviation ~0.003.
        assert!((ones as f64 / draws as f64 - 0.75).abs() < 0.015);
    }

    #[test]
    fn bic_counts_parameters() {
        let ln_2pi = (2.0 * std::f64::consts::PI).ln();
        let g = Gaussian::new(v(&[0.0, 0.0]), DMatrix::identity(2, 2)).expect("valid");
        let model = Gmm::new(vec![0.5, 0.5], vec![g.clone(), g]).expect("valid");
        let data = [v(&[0.0, 0.0]), v(&[1.0, 0.0])];
        // p = 1 + 4 + 6 = 11.
        let expected = -2.0 * model.log_likelihood(&data) + 11.0 * 2f64.ln();
        assert!((model.bic(&data) - expected).abs() < 1e-12);
        assert!(
            (model.log_likelihood(&data) - (2.0 * -ln_2pi - 0.5)).abs() < 1e-12,
            "{}",
            model.log_likelihood(&data)
        );
    }

    #[test]
    fn lost_components_do_not_produce_nan() {
        // Five distinct points, many duplicates: more components than distinct clusters.
        let mut data = vec![v(&[0.0, 0.0]); 20];
        data.extend(vec![v(&[1.0, 1.0]); 20]);
        data.extend([v(&[5.0, 5.0]), v(&[5.0, 6.0]), v(&[6.0, 5.0])]);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let model = Gmm::fit(&data, &opts(6), &mut rng).expect("fit");
        assert_eq!(model.len(), 6);
        assert!((model.weights().iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert!(model.log_likelihood(&data).is_finite());
        for c in model.components() {
            assert!(c.mean().iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn empty_component_is_reseeded_at_worst_point() {
        let data = [
            v(&[0.0, 0.0]),
            v(&[1.0, 0.0]),
            v(&[0.0, 1.0]),
            v(&[9.0, 9.0]),
        ];
        let x = points_matrix(&data, 2);
        let o = opts(2);
        let global = weighted_ml(&x, &[0.25; 4], o.regularization, &mut DMatrix::zeros(4, 2))
            .expect("global fit");
        let mut em = Em::new(&x, &o, &global);
        // Component 0 owns every point, component 1 none; point 3 is the worst explained.
        em.resp = vec![1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        em.log_density = vec![-1.0, -2.0, -2.0, -50.0];
        let (components, weights) = em.m_step().expect("m-step");
        assert_eq!(components[1].mean(), &data[3]);
        assert_eq!(components[1].cov(), global.cov());
        assert!((weights[0] - 0.8).abs() < 1e-15 && (weights[1] - 0.2).abs() < 1e-15);
        assert!((components[0].mean() - v(&[2.5, 2.5])).amax() < 1e-15);
    }

    #[test]
    fn fit_rejects_bad_input() {
        let data = three_clusters(1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(
            Gmm::fit(&data[..2], &opts(3), &mut rng).unwrap_err(),
            DensityError::TooFewPoints { needed: 3, got: 2 }
        );
        let mut nan = data.clone();
        nan[17] = v(&[f64::NAN, 0.0]);
        assert_eq!(
            Gmm::fit(&nan, &opts(2), &mut rng).unwrap_err(),
            DensityError::NonFinite { point: 17 }
        );
        assert!(matches!(
            Gmm::fit(&data, &opts(0), &mut rng),
            Err(DensityError::BadOptions(_))
        ));
        let no_restarts = EmOptions {
            restarts: 0,
            ..opts(2)
        };
        assert!(matches!(
            Gmm::fit(&data, &no_restarts, &mut rng),
            Err(DensityError::BadOptions(_))
        ));
    }

    #[test]
    fn serde_round_trip_and_invalid_weights() {
        let data = three_clusters(12);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let model = Gmm::fit(&data, &opts(3), &mut rng).expect("fit");
        let json = serde_json::to_string(&model).expect("serialise");
        let back: Gmm = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back.weights().len(), 3);
        for (a, b) in back.weights().iter().zip(model.weights()) {
            assert!((a - b).abs() <= 1e-15 * b.abs());
        }
        for x in &data[..50] {
            assert!((back.log_pdf(x) - model.log_pdf(x)).abs() < 1e-12);
        }

        let g = Gaussian::new(v(&[0.0]), DMatrix::identity(1, 1)).expect("valid");
        let h = Gaussian::new(v(&[0.0, 0.0]), DMatrix::identity(2, 2)).expect("valid");
        assert!(matches!(
            Gmm::new(vec![0.5, 0.6], vec![g.clone(), g.clone()]),
            Err(DensityError::BadWeights(_))
        ));
        assert!(matches!(
            Gmm::new(vec![1.5, -0.5], vec![g.clone(), g.clone()]),
            Err(DensityError::BadWeights(_))
        ));
        assert!(matches!(
            Gmm::new(vec![1.0], vec![g.clone(), g.clone()]),
            Err(DensityError::BadWeights(_))
        ));
        assert_eq!(
            Gmm::new(vec![0.5, 0.5], vec![g.clone(), h]).unwrap_err(),
            DensityError::Dimension {
                expected: 1,
                found: 2
            }
        );
        assert_eq!(
            Gmm::new(vec![], vec![]).unwrap_err(),
            DensityError::NoComponents
        );
        let bad = r#"{"weights":[0.7,0.7],"components":[{"mean":[0.0],"cov":[[1.0]]},{"mean":[1.0],"cov":[[1.0]]}]}"#;
        let err = serde_json::from_str::<Gmm>(bad).unwrap_err();
        assert!(err.to_string().contains("sum to"), "{err}");
        let good = r#"{"weights":[0.25,0.75],"components":[{"mean":[0.0],"cov":[[1.0]]},{"mean":[2.0],"cov":[[1.0]]}]}"#;
        let model: Gmm = serde_json::from_str(good).expect("valid file");
        assert_eq!(serde_json::to_string(&model).expect("serialise"), good);
    }
}
