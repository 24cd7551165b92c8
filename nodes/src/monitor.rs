//! `reskill_precondition_monitor`: on every belief, the current model's judgement of it
//! (`/reskill/symbolic_state`): the probability of each precondition (one per nominal skill,
//! then the goal), which hold, the skill to run and whether the state is a failure, as the
//! evaluation protocol judges the believed state (`Chain::applicable_skill`). Without a model
//! it publishes nothing and says so once; it follows `/reskill/model` (see [`ModelWatch`]).
//! For a viewer, the probabilities as text above the hand ([`markers::preconditions`]).

use crate::markers::{self, Markers};
use crate::ros;
use crate::ros::model_watch::{advertise, subscribe};
use crate::ros::params::{self, Declared, Get, Values};
use crate::ros::shell::Shell;
use crate::ros::wake::{IDLE, Wake};
use reskill::method::precondition::{Chain, HOLDS_AT};
use reskill::robot::world::{self, WorldState};
use reskill_msgs::RosType;
use reskill_msgs::reskill_msgs::{Belief, SymbolicState};
use reskill_msgs::std_msgs::Header;
use ros2_client::ros2::LogLevel;
use ros2_client::{Publisher, Subscription};
use std::sync::atomic::{AtomicBool, Ordering};

pub const NODE: &str = "reskill_precondition_monitor";

/// What a chain of preconditions says of a state.
#[derive(Clone, Debug, PartialEq)]
pub struct Judgement {
    pub names: Vec<String>,
    pub probability: Vec<f64>,
    pub holds: Vec<bool>,
    pub applicable_skill: Option<usize>,
    /// The goal's precondition (the last) holds.
    pub goal: bool,
    /// No skill's precondition holds and the goal's does not.
    pub failure: bool,
}

/// Judges `s` with `chain`; a state with a value that is not finite is refused.
/// The judgement `j` of `state` (stamped `header`) by the model `sha256`, as published.
pub fn symbolic_state(
    j: Judgement,
    header: Header,
    state: [f64; world::DIM],
    sha256: &str,
) -> SymbolicState {
    SymbolicState {
        header,
        names: j.names,
        probability: j.probability,
        holds: j.holds,
        applicable_skill: j.applicable_skill.map_or(-1, |i| i as i32),
        goal: j.goal,
        failure: j.failure,
        state,
        model_sha256: sha256.to_string(),
    }
}

pub fn judge(chain: &Chain, s: &[f64; world::DIM]) -> Result<Judgement, String> {
    finite_state(s)?;
    let s = WorldState(*s);
    let probability: Vec<f64> = chain
        .preconditions
        .iter()
        .map(|p| p.probability(&s))
        .collect();
    let holds: Vec<bool> = probability.iter().map(|&p| p >= HOLDS_AT).collect();
    let applicable_skill = chain.applicable_skill(&s);
    let goal = holds.last().copied().unwrap_or(false);
    Ok(Judgement {
        names: chain.preconditions.iter().map(|p| p.name.clone()).collect(),
        probability,
        holds,
        applicable_skill,
        goal,
        failure: applicable_skill.is_none() && !goal,
    })
}

/// Refuses a state with a value that is not finite, naming it.
pub fn finite_state(s: &[f64]) -> Result<(), String> {
    if s.len() != world::DIM {
        return Err(format!(
            "{} values: a state has {} ({})",
            s.len(),
            world::DIM,
            world::NAMES.join(", ")
        ));
    }
    match s.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(format!(
            "{} (state[{i}]) is {}: every value must be finite",
            world::NAMES[i],
            s[i]
        )),
        None => Ok(()),
    }
}

/// The node's parameters.
pub fn declared() -> Vec<Declared> {
    vec![
        params::text("model", ""),
        params::ros_name("model_topic", "/reskill/model"),
        params::ros_name("belief_topic", "/reskill/belief"),
        params::ros_name("symbolic_state_topic", "/reskill/symbolic_state"),
    ]
    .into_iter()
    .chain(Markers::declared("/reskill/markers/preconditions"))
    .collect()
}

pub struct MonitorNode {
    shell: Shell,
    beliefs: Subscription<Belief>,
    wake: Wake,
    symbolic: Publisher<SymbolicState>,
    markers: Markers,
    /// Whether the lack of a model, and a refused belief since the last good one, were logged.
    said_no_model: bool,
    said_refused: bool,
}

impl MonitorNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let mut shell = Shell::new(NODE, &values)?;
        let qos = ros::reliable(ros::JUDGING_DEPTH);
        let mut beliefs = subscribe(
            &mut shell.node,
            &values.string("belief_topic"),
            Belief::type_name(),
            qos.clone(),
        )?;
        let mut wake = Wake::new()?;
        wake.watch(&mut beliefs)?;
        shell.model.watch(&mut wake)?;
        let symbolic = advertise(
            &mut shell.node,
            &values.string("symbolic_state_topic"),
            SymbolicState::type_name(),
            qos,
        )?;
        let markers = Markers::new(&mut shell.node, &values)?;
        ros::spin(&mut shell.node)?;
        let me = MonitorNode {
            shell,
            beliefs,
            wake,
            symbolic,
            markers,
            said_no_model: false,
            said_refused: false,
        };
        me.shell.say_model(
            "monitoring",
            "no model loaded: waiting for one on /reskill/model",
        );
        Ok(me)
    }

    /// Runs until `stop` is set (SIGINT or SIGTERM).
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            self.shell.follow_model();
            let mut any = false;
            while let Ok(Some((b, _))) = self.beliefs.take() {
                any = true;
                self.judge(b);
            }
            if !any {
                self.wake.wait(IDLE);
            }
        }
        self.shell.log(LogLevel::Info, "stopping");
        Ok(())
    }

    fn judge(&mut self, belief: Belief) {
        let Some(model) = self.shell.model.current() else {
            if !self.said_no_model {
                self.said_no_model = true;
                self.shell.log(
                    LogLevel::Warn,
                    "no model loaded: no symbolic state is published until one is announced on /reskill/model",
                );
            }
            return;
        };
        match judge(&model.model.state.chain, &belief.state) {
            Ok(j) => {
                let msg = symbolic_state(j, belief.header, belief.state, &model.info.sha256);
                if self.markers.due(msg.header.stamp) {
                    self.markers.publish(markers::preconditions(&msg));
                }
                let _ = self.symbolic.publish(msg);
                self.said_refused = false;
            }
            Err(why) => {
                if !self.said_refused {
                    self.said_refused = true;
                    self.shell
                        .log(LogLevel::Warn, &format!("belief refused: {why}"));
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use reskill::method::precondition::Precondition;

    /// A state at rest in front of a shut door at 0.6 m, the TCP at `tcp_from_handle` from the
    /// handle and the gripper opened `gripper` wide; `hinge` the door's opening.
    pub(crate) fn state(tcp_from_handle: [f64; 3], gripper: f64, hinge: f64) -> [f64; world::DIM] {
        let mut s = [0.0; world::DIM];
        let handle = [0.6, 0.0, 0.8];
        s[world::GRIPPER] = gripper;
        for i in 0..3 {
            s[world::HANDLE + i] = handle[i];
            s[world::TCP + i] = handle[i] + tcp_from_handle[i];
        }
        s[world::HINGE_ANGLE] = hinge;
        s
    }

    /// `n` states scattered a few mm and mrad about `s`.
    pub(crate) fn around(s: [f64; world::DIM], n: usize, seed: u64) -> Vec<WorldState> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let mut x = s;
                for i in [world::GRIPPER, world::TCP, world::TCP + 1, world::TCP + 2] {
                    x[i] += rng.random_range(-0.004..0.004);
                }
                for i in [world::HANDLE_ANGLE, world::HINGE_ANGLE, world::TCP_ROLL] {
                    x[i] += rng.random_range(-0.02..0.02);
                }
                WorldState(x)
            })
            .collect()
    }

    /// Where the three skills start: 10 cm before the handle open; at it closed; at it closed,
    /// the door ajar. The goal: the door open.
    pub(crate) const STARTS: [([f64; 3], f64, f64); 4] = [
        ([-0.1, 0.0, 0.0], 0.08, 0.0),
        ([0.0, 0.0, 0.0], 0.02, 0.0),
        ([0.0, 0.0, 0.0], 0.02, 0.15),
        ([0.0, 0.0, 0.0], 0.02, 0.5),
    ];

    /// A chain whose preconditions hold at [`STARTS`] and nowhere else.
    pub(crate) fn chain() -> Chain {
        let names = ["ReachAndGraspHandle", "RotateHandle", "PullHandle", "goal"];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let preconditions = (0..4)
            .map(|i| {
                let (t, g, h) = STARTS[i];
                let positives = around(state(t, g, h), 30, i as u64);
                let negatives: Vec<WorldState> = (0..4)
                    .filter(|&j| j != i)
                    .flat_map(|j| {
                        let (t, g, h) = STARTS[j];
                        around(state(t, g, h), 10, 10 + j as u64)
                    })
                    .collect();
                Precondition::fit(names[i], &positives, &negatives, 2, &mut rng).unwrap()
            })
            .collect();
        Chain {
            preconditions,
            holdout_accuracy: vec![1.0; 4],
            samples: vec![(30, 30); 4],
            runs: 0,
        }
    }

    #[test]
    fn the_judgement_follows_the_chain() {
        let chain = chain();
        let (t, g, h) = STARTS[0];
        let j = judge(&chain, &state(t, g, h)).unwrap();
        assert_eq!(j.names[0], "ReachAndGraspHandle");
        assert_eq!(j.holds, [true, false, false, false]);
        assert_eq!(
            (j.applicable_skill, j.goal, j.failure),
            (Some(0), false, false)
        );
        assert!(j.probability.iter().all(|p| (0.0..=1.0).contains(p)));
        let (t, g, h) = STARTS[3];
        let j = judge(&chain, &state(t, g, h)).unwrap();
        assert_eq!((j.applicable_skill, j.goal, j.failure), (None, true, false));
        // Closed on nothing, 5 cm beside the handle: no skill can start, and not the goal.
        let j = judge(&chain, &state([0.0, 0.05, 0.0], 0.0, 0.0)).unwrap();
        assert_eq!((j.applicable_skill, j.goal, j.failure), (None, false, true));
        let mut bad = state(t, g, h);
        bad[0] = f64::INFINITY;
        assert!(judge(&chain, &bad).unwrap_err().contains("q1"));
    }

    #[test]
    fn a_state_that_is_not_finite_is_refused_by_name() {
        let mut s = [0.0; world::DIM];
        assert!(finite_state(&s).is_ok());
        s[15] = f64::NAN;
        let e = finite_state(&s).unwrap_err();
        assert!(e.contains("hinge_angle") && e.contains("finite"), "{e}");
        assert!(finite_state(&s[..3]).unwrap_err().contains("3 values"));
    }
}
