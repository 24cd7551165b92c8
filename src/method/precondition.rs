//! Preconditions: generative classifiers rho(s) = P(+ | s) from a Gaussian over the states a skill
//! succeeds from (D+) and a GMM over those it fails from (D-), learned by precondition chaining
//! backwards from the goal.

use crate::method::features::{Standardizer, features};
use crate::method::gaussian::{DensityError, Gaussian, log_sum_exp};
use crate::method::gmm::{EmOptions, Gmm};
use crate::robot::episode::episode_rng;
use crate::robot::task::Task;
use crate::robot::world::WorldState;
use nalgebra::{DVector, Vector3};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Regularisation of the densities in standardised feature space: at least half a resolution of
/// spread in every direction, so that a feature no positive sample varied in does not reject
/// states that differ from them by less than the simulation and perception resolve.
const REGULARIZATION: f64 = 0.25;

/// A precondition holds where rho(s) = P(+ | s) is at least this.
pub const HOLDS_AT: f64 = 0.5;

/// A learned precondition.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Precondition {
    pub name: String,
    pub standardizer: Standardizer,
    /// D+: where the skill succeeds from.
    pub positive: Gaussian,
    /// D-: where it fails from.
    pub negative: Gmm,
    /// ln of the positive class prior over the negative one.
    pub log_prior_ratio: f64,
}

impl Precondition {
    /// Fits rho from labelled states. D- is the negatives' GMM plus a broad background (five times
    /// the spread of all the samples, a tenth of D-'s mass), so that far from every sample rho
    /// falls to zero instead of extrapolating a ratio of two tails.
    pub fn fit<R: Rng + ?Sized>(
        name: &str,
        positives: &[WorldState],
        negatives: &[WorldState],
        negative_components: usize,
        rng: &mut R,
    ) -> Result<Self, DensityError> {
        if positives.len() < 2 {
            return Err(DensityError::TooFewPoints {
                needed: 2,
                got: positives.len(),
            });
        }
        let pos: Vec<DVector<f64>> = positives.iter().map(features).collect();
        let neg: Vec<DVector<f64>> = negatives.iter().map(features).collect();
        let all: Vec<DVector<f64>> = pos.iter().chain(neg.iter()).cloned().collect();
        let standardizer = Standardizer::fit(&all, &crate::method::features::RESOLUTION)?;
        let pos: Vec<DVector<f64>> = pos.iter().map(|x| standardizer.apply(x)).collect();
        let neg: Vec<DVector<f64>> = neg.iter().map(|x| standardizer.apply(x)).collect();
        let positive = Gaussian::fit(&pos, REGULARIZATION)?;
        let d = positive.dim();
        let background =
            Gaussian::new(DVector::zeros(d), nalgebra::DMatrix::identity(d, d) * 25.0)?;
        let (negative, log_prior_ratio) = if neg.len() >= 2 {
            let opts = EmOptions {
                components: negative_components.clamp(1, neg.len()),
                regularization: REGULARIZATION,
                ..EmOptions::default()
            };
            let fitted = Gmm::fit(&neg, &opts, rng)?;
            let mut weights: Vec<f64> = fitted.weights().iter().map(|w| 0.9 * w).collect();
            weights.push(0.1);
            let mut components = fitted.components().to_vec();
            components.push(background);
            (
                Gmm::new(weights, components)?,
                (pos.len() as f64 / neg.len() as f64).ln(),
            )
        } else {
            (Gmm::new(vec![1.0], vec![background])?, 0.0)
        };
        Ok(Precondition {
            name: name.to_string(),
            standardizer,
            positive,
            negative,
            log_prior_ratio,
        })
    }

    /// log f_{D+}(s), in standardised feature space (the REPS reward's shaping term).
    pub fn log_density(&self, s: &WorldState) -> f64 {
        self.positive
            .log_pdf(&self.standardizer.apply(&features(s)))
    }

    /// rho(s) = P(+ | s).
    pub fn probability(&self, s: &WorldState) -> f64 {
        self.probability_standardized(&self.standardizer.apply(&features(s)))
    }

    fn probability_standardized(&self, x: &DVector<f64>) -> f64 {
        let lp = self.positive.log_pdf(x) + self.log_prior_ratio;
        let ln = self.negative.log_pdf(x);
        (lp - log_sum_exp(&[lp, ln])).exp()
    }

    /// The features (see [`features`]) of a state drawn from D+ where rho holds: the first of
    /// `tries` draws that lands there, else D+'s mean (the tails of D+ reach into D-).
    pub fn draw_where_it_holds<R: Rng + ?Sized>(&self, tries: usize, rng: &mut R) -> DVector<f64> {
        let z = (0..tries)
            .map(|_| self.positive.sample(rng))
            .find(|z| self.probability_standardized(z) >= HOLDS_AT)
            .unwrap_or_else(|| self.positive.mean().clone());
        self.standardizer.invert(&z)
    }

    pub fn holds(&self, s: &WorldState) -> bool {
        self.probability(s) >= HOLDS_AT
    }
}

/// A precondition that could not be learned.
#[derive(Debug, thiserror::Error)]
#[error("precondition {name} ({positives} positive and {negatives} negative samples): {source}")]
pub struct ChainError {
    pub name: String,
    pub positives: usize,
    pub negatives: usize,
    pub source: DensityError,
}

/// Settings of precondition chaining.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainingConfig {
    /// Labelled start states sampled per skill (and for the goal).
    pub samples_per_skill: usize,
    /// Handle-estimate noise of the prefix runs that produce the samples (m).
    pub sample_sigma: f64,
    /// Half-width of the TCP displacement that varies the first skill's start (m).
    pub start_displacement: f64,
    /// Share of the samples held out to measure accuracy.
    pub holdout: f64,
    /// Components of the negative GMM (authors: 4).
    pub negative_components: usize,
}

/// What chaining learned and how well each precondition classifies held-out samples.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Chain {
    /// rho_0 .. rho_{k-1} (the start of each nominal skill), then rho_goal.
    pub preconditions: Vec<Precondition>,
    /// Held-out accuracy of each precondition, same order.
    pub holdout_accuracy: Vec<f64>,
    /// Labelled samples per precondition (positives, negatives).
    pub samples: Vec<(usize, usize)>,
    /// Nominal runs executed in all.
    pub runs: usize,
}

/// A learned precondition with its held-out accuracy and (positive, negative) sample counts.
type Fitted = (Precondition, f64, (usize, usize));

/// One labelled sample: the start state of a skill and the state it ended in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    start: WorldState,
    end: WorldState,
    door_open: bool,
}

/// Runs the prefix skills 0..i with noisy estimates, then skill i with the exact estimate.
pub fn sample_skill(
    task: &Task,
    i: usize,
    cfg: &ChainingConfig,
    seed: u64,
    index: u64,
) -> Option<Sample> {
    let mut rng = episode_rng(seed, index);
    let mut sim = task.new_sim(&mut rng).ok()?;
    let est = crate::robot::perception::SimulatedEstimator::new(cfg.sample_sigma);
    let h = cfg.start_displacement;
    let offset = Vector3::new(
        rng.random_range(-h..=h),
        rng.random_range(-h..=h),
        rng.random_range(-h..=h),
    );
    task.displace_tcp(&mut sim, offset);
    for prefix in 0..i {
        let belief = task.perceive(&sim, &est, &mut rng);
        let Ok(()) = task.run_nominal(&mut sim, prefix, &belief);
    }
    let start = sim.world_state();
    let exact = task.exact(&sim);
    let Ok(()) = task.run_nominal(&mut sim, i, &exact);
    Some(Sample {
        start,
        end: sim.world_state(),
        door_open: task.door_open(&sim),
    })
}

/// Splits labelled states into a training and a held-out part, fits, and measures accuracy.
fn fit_with_holdout<R: Rng + ?Sized>(
    name: &str,
    labelled: &[(WorldState, bool)],
    cfg: &ChainingConfig,
    rng: &mut R,
) -> Result<Fitted, ChainError> {
    let mut order: Vec<usize> = (0..labelled.len()).collect();
    order.shuffle(rng);
    let n_hold = ((labelled.len() as f64) * cfg.holdout).round() as usize;
    let (hold, train) = order.split_at(n_hold);
    let pick = |idx: &[usize], label: bool| -> Vec<WorldState> {
        idx.iter()
            .filter(|&&k| labelled[k].1 == label)
            .map(|&k| labelled[k].0)
            .collect()
    };
    let pos = labelled.iter().filter(|l| l.1).count();
    let rho = Precondition::fit(
        name,
        &pick(train, true),
        &pick(train, false),
        cfg.negative_components,
        rng,
    )
    .map_err(|source| ChainError {
        name: name.to_string(),
        positives: pos,
        negatives: labelled.len() - pos,
        source,
    })?;
    // Without a held-out part, the accuracy is measured on the training samples.
    let judged = if hold.is_empty() { train } else { hold };
    let correct = judged
        .iter()
        .filter(|&&k| rho.holds(&labelled[k].0) == labelled[k].1)
        .count();
    let accuracy = correct as f64 / judged.len().max(1) as f64;
    Ok((rho, accuracy, (pos, labelled.len() - pos)))
}

/// Precondition chaining backwards from the goal, on each skill's `samples`. Skill i's samples
/// are labelled by whether the already-learned rho_{i+1} holds where the skill ended (the goal
/// by the door being open).
pub fn chain<R: Rng + ?Sized>(
    task: &Task,
    samples: &[Vec<Sample>],
    cfg: &ChainingConfig,
    rng: &mut R,
) -> Result<Chain, ChainError> {
    let k = task.skills.nominal.len();
    let runs = samples.iter().map(Vec::len).sum();
    let mut rhos: Vec<Option<Fitted>> = (0..=k).map(|_| None).collect();
    // The goal: the door open at the end of the last skill.
    let goal: Vec<(WorldState, bool)> = samples[k - 1]
        .iter()
        .map(|s| (s.end, s.door_open))
        .collect();
    rhos[k] = Some(fit_with_holdout("goal", &goal, cfg, rng)?);
    for i in (0..k).rev() {
        let next = &rhos[i + 1].as_ref().expect("chained from the goal down").0;
        let labelled: Vec<(WorldState, bool)> = samples[i]
            .iter()
            .map(|s| {
                (
                    s.start,
                    if i + 1 == k {
                        s.door_open
                    } else {
                        next.holds(&s.end)
                    },
                )
            })
            .collect();
        rhos[i] = Some(fit_with_holdout(
            &task.skills.nominal[i].name,
            &labelled,
            cfg,
            rng,
        )?);
    }
    let mut chain = Chain {
        preconditions: vec![],
        holdout_accuracy: vec![],
        samples: vec![],
        runs,
    };
    for (rho, acc, counts) in rhos.into_iter().flatten() {
        chain.preconditions.push(rho);
        chain.holdout_accuracy.push(acc);
        chain.samples.push(counts);
    }
    Ok(chain)
}

impl Chain {
    /// The nominal skill to run in `s`: the one whose precondition holds closest to the goal.
    /// Whether the goal itself is reached the robot measures (the door's opening), so the
    /// learned goal precondition shapes rewards but does not stop episodes.
    pub fn applicable_skill(&self, s: &WorldState) -> Option<usize> {
        let k = self.preconditions.len() - 1;
        (0..k).rev().find(|&i| self.preconditions[i].holds(s))
    }

    /// Whether `s`, with the door not open, is a failure: no skill's precondition holds.
    pub fn is_failure(&self, s: &WorldState) -> bool {
        self.applicable_skill(s).is_none()
    }
}
