//! `reskill_failure_classifier`: the failure mode of a failure state and its posterior under
//! the model's failure-mode GMM. On every symbolic state judged a failure it publishes
//! `/reskill/failure_mode` for the state judged (the symbolic state carries it, so the mode is
//! that of exactly the state the monitor judged); `/reskill/classify_failure` answers for any
//! state. It follows `/reskill/model` (see [`ModelWatch`]). For a viewer, the mode as text
//! above the hand, under the monitor's lines, gone when the state is no failure
//! ([`markers::failure_mode`]).

use crate::markers::{self, Markers};
use crate::monitor::{finite_state, judge};
use crate::ros;
use crate::ros::model_watch::{advertise, subscribe};
use crate::ros::params::{self, Declared, Get, Values};
use crate::ros::shell::Shell;
use crate::ros::wake::{IDLE, Wake};
use reskill::method::cluster::FailureModes;
use reskill::method::features::features;
use reskill::method::precondition::Chain;
use reskill::robot::world::{self, WorldState};
use reskill_msgs::reskill_msgs::{
    ClassifyFailure, ClassifyFailureRequest, ClassifyFailureResponse, FailureMode, SymbolicState,
};
use reskill_msgs::std_msgs::Header;
use reskill_msgs::{RosService, RosType};
use ros2_client::ros2::LogLevel;
use ros2_client::{Publisher, Server, ServiceMapping, Subscription};
use std::sync::atomic::{AtomicBool, Ordering};

pub const NODE: &str = "reskill_failure_classifier";

/// A state's failure mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Classified {
    pub mode: usize,
    /// p(mode | state) for every mode.
    pub posterior: Vec<f64>,
    /// The state is a failure as the precondition monitor judges one.
    pub is_failure: bool,
}

/// The failure mode of `s` (the most probable component, as `FailureModes::classify`) and the
/// posterior over all modes; refuses a state that is not finite, or one so far from every mode
/// that the posterior cannot be computed.
/// The mode `c` of the failure `state` (stamped `header`) by the model `sha256`, as published.
pub fn failure_mode(
    c: Classified,
    header: Header,
    state: [f64; world::DIM],
    sha256: &str,
) -> FailureMode {
    FailureMode {
        header,
        mode: c.mode as i32,
        posterior: c.posterior,
        state,
        model_sha256: sha256.to_string(),
    }
}

pub fn classify(
    modes: &FailureModes,
    chain: &Chain,
    s: &[f64; world::DIM],
) -> Result<Classified, String> {
    finite_state(s)?;
    if modes.is_empty() {
        return Err("the model has no failure modes".into());
    }
    let s = WorldState(*s);
    let posterior = modes
        .gmm
        .posterior(&modes.standardizer.apply(&features(&s)));
    if posterior.iter().any(|p| !p.is_finite()) {
        return Err("the state is too far from every failure mode for a posterior".into());
    }
    Ok(Classified {
        mode: modes.classify(&s),
        posterior,
        is_failure: judge(chain, &s.0)?.failure,
    })
}

/// The node's parameters.
pub fn declared() -> Vec<Declared> {
    vec![
        params::text("model", ""),
        params::ros_name("model_topic", "/reskill/model"),
        params::ros_name("symbolic_state_topic", "/reskill/symbolic_state"),
        params::ros_name("failure_mode_topic", "/reskill/failure_mode"),
        params::ros_name("classify_service", "/reskill/classify_failure"),
    ]
    .into_iter()
    .chain(Markers::declared("/reskill/markers/failure_mode"))
    .collect()
}

type ClassifyServer = Server<ClassifyFailureRequest, ClassifyFailureResponse>;

pub struct ClassifierNode {
    shell: Shell,
    symbolic: Subscription<SymbolicState>,
    modes: Publisher<FailureMode>,
    server: ClassifyServer,
    wake: Wake,
    markers: Markers,
    /// A failure mode is drawn, to be taken away when the state is no failure.
    drawn: bool,
    said_refused: bool,
}

impl ClassifierNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let mut shell = Shell::new(NODE, &values)?;
        let qos = ros::reliable(ros::JUDGING_DEPTH);
        let mut symbolic = subscribe(
            &mut shell.node,
            &values.string("symbolic_state_topic"),
            SymbolicState::type_name(),
            qos.clone(),
        )?;
        let modes = advertise(
            &mut shell.node,
            &values.string("failure_mode_topic"),
            FailureMode::type_name(),
            qos,
        )?;
        let mut server = shell
            .node
            .create_server(
                ServiceMapping::Enhanced,
                &ros::name(&values.string("classify_service"))?,
                &ClassifyFailure::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("classify service: {e:?}"))?;
        let markers = Markers::new(&mut shell.node, &values)?;
        let mut wake = Wake::new()?;
        wake.watch(&mut symbolic)?;
        wake.watch(&mut server)?;
        shell.model.watch(&mut wake)?;
        ros::spin(&mut shell.node)?;
        let me = ClassifierNode {
            shell,
            symbolic,
            modes,
            server,
            wake,
            markers,
            drawn: false,
            said_refused: false,
        };
        me.shell.say_model(
            "classifying",
            "no model loaded: waiting for one on /reskill/model",
        );
        Ok(me)
    }

    /// Runs until `stop` is set (SIGINT or SIGTERM).
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            self.shell.follow_model();
            let mut any = false;
            loop {
                match self.server.receive_request() {
                    Ok(Some((id, req))) => {
                        any = true;
                        let resp = self.answer(&req);
                        if let Err(e) = self.server.send_response(id, resp) {
                            self.shell
                                .log(LogLevel::Warn, &format!("classify_failure answer: {e:?}"));
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        // A request that does not decode: its client gets no answer.
                        self.shell
                            .log(LogLevel::Warn, &format!("classify_failure request: {e:?}"));
                        break;
                    }
                }
            }
            while let Ok(Some((s, _))) = self.symbolic.take() {
                any = true;
                if s.failure {
                    self.publish(s);
                } else if self.drawn {
                    self.drawn = false;
                    self.markers.publish(markers::no_failure_mode(&s.header));
                }
            }
            if !any {
                self.wake.wait(IDLE);
            }
        }
        self.shell.log(LogLevel::Info, "stopping");
        Ok(())
    }

    fn answer(&self, req: &ClassifyFailureRequest) -> ClassifyFailureResponse {
        let refuse = |message: String| ClassifyFailureResponse {
            success: false,
            message,
            mode: -1,
            posterior: vec![],
            is_failure: false,
        };
        let Some(model) = self.shell.model.current() else {
            return refuse("no model loaded".into());
        };
        let s = &model.model.state;
        match classify(&s.failure_modes, &s.chain, &req.state) {
            Ok(c) => ClassifyFailureResponse {
                success: true,
                message: String::new(),
                mode: c.mode as i32,
                posterior: c.posterior,
                is_failure: c.is_failure,
            },
            Err(why) => refuse(why),
        }
    }

    fn publish(&mut self, judged: SymbolicState) {
        let Some(model) = self.shell.model.current() else {
            return;
        };
        let s = &model.model.state;
        match classify(&s.failure_modes, &s.chain, &judged.state) {
            Ok(c) => {
                let lines = judged.names.len() + 1;
                let msg = failure_mode(c, judged.header, judged.state, &model.info.sha256);
                if self.markers.due(msg.header.stamp) {
                    self.drawn = true;
                    self.markers.publish(markers::failure_mode(&msg, lines));
                }
                let _ = self.modes.publish(msg);
                self.said_refused = false;
            }
            Err(why) => {
                if !self.said_refused {
                    self.said_refused = true;
                    self.shell.log(
                        LogLevel::Warn,
                        &format!("failure state not classified: {why}"),
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::tests::{around, chain, state};
    use rand::SeedableRng;
    use reskill::method::cluster::ClusteringConfig;

    #[test]
    fn the_mode_is_the_most_probable_and_the_posterior_sums_to_one() {
        // Two kinds of failure: closed on nothing beside the handle, and slipped off it with
        // the door ajar.
        let beside = state([0.0, 0.05, 0.0], 0.0, 0.0);
        let slipped = state([-0.1, 0.0, 0.05], 0.0, 0.3);
        let failures: Vec<WorldState> = around(beside, 100, 1)
            .into_iter()
            .chain(around(slipped, 100, 2))
            .collect();
        let cfg = ClusteringConfig {
            max_components: 2,
            restarts: 2,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let modes = FailureModes::fit(&failures, &cfg, &mut rng).unwrap();
        assert_eq!(modes.len(), 2, "BIC: {:?}", modes.bic);
        let chain = chain();
        let a = classify(&modes, &chain, &beside).unwrap();
        let b = classify(&modes, &chain, &slipped).unwrap();
        assert_ne!(a.mode, b.mode);
        for c in [&a, &b] {
            assert!((c.posterior.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            assert!(c.posterior[c.mode] > 0.99, "{:?}", c.posterior);
            assert!(c.is_failure);
        }
        let mut nan = beside;
        nan[7] = f64::NAN;
        let e = classify(&modes, &chain, &nan).unwrap_err();
        assert!(e.contains("gripper") && e.contains("NaN"), "{e}");
    }
}
