//! Failure modes: the discovered failure states clustered by a GMM over their standardised
//! features (number of modes by BIC). The GMM is the failure classifier.

use crate::method::features::{Standardizer, features};
use crate::method::gaussian::DensityError;
use crate::method::gmm::{EmOptions, Gmm};
use crate::robot::world::WorldState;
use nalgebra::DVector;
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusteringConfig {
    /// Largest number of failure modes BIC may choose.
    pub max_components: usize,
    /// EM restarts per number of components.
    pub restarts: usize,
}

/// The failure classifier.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FailureModes {
    pub standardizer: Standardizer,
    pub gmm: Gmm,
    /// BIC of each number of modes tried (index 0: one mode).
    pub bic: Vec<f64>,
}

impl FailureModes {
    pub fn fit<R: Rng + ?Sized>(
        failures: &[WorldState],
        cfg: &ClusteringConfig,
        rng: &mut R,
    ) -> Result<Self, DensityError> {
        let x: Vec<DVector<f64>> = failures.iter().map(features).collect();
        let standardizer = Standardizer::fit(&x, &crate::method::features::RESOLUTION)?;
        let z: Vec<DVector<f64>> = x.iter().map(|v| standardizer.apply(v)).collect();
        let opts = EmOptions {
            restarts: cfg.restarts,
            regularization: 1e-4,
            ..EmOptions::default()
        };
        let (gmm, bic) = Gmm::fit_bic(&z, cfg.max_components, &opts, rng)?;
        // A component no failure falls into is no failure mode: nothing to recover from.
        let mut members = vec![0usize; gmm.len()];
        for x in &z {
            members[gmm.classify(x)] += 1;
        }
        let keep: Vec<usize> = (0..gmm.len()).filter(|&c| members[c] > 0).collect();
        let total: f64 = keep.iter().map(|&c| gmm.weights()[c]).sum();
        let gmm = Gmm::new(
            keep.iter().map(|&c| gmm.weights()[c] / total).collect(),
            keep.iter().map(|&c| gmm.components()[c].clone()).collect(),
        )?;
        Ok(FailureModes {
            standardizer,
            gmm,
            bic,
        })
    }

    pub fn len(&self) -> usize {
        self.gmm.len()
    }

    pub fn is_empty(&self) -> bool {
        self.gmm.len() == 0
    }

    /// The failure mode of a state.
    pub fn classify(&self, s: &WorldState) -> usize {
        self.gmm.classify(&self.standardizer.apply(&features(s)))
    }
}
