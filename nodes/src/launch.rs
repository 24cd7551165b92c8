//! `reskill launch`: the node set as one command. It starts the nodes (the sim too unless
//! `--no-sim`, as on a real Panda), each with the same parameter files (a node reads its own
//! section) and its stderr in a log file, waits until every node is up and the graph's topics
//! are matched, restarts a node that dies, and stops them all on Ctrl-C or SIGTERM. With
//! `--train` and `--evaluate` it runs the main job through the nodes: train recoveries through
//! the trainer's action, then run the evaluation episodes of every strategy through the
//! executor's action, and compare them with the same model evaluated in-process. With `--view`
//! it also serves the view to Foxglove (`reskill view`).

use crate::judge::Judge;
use crate::ros;
use crate::ros::model_watch;
use crate::ros::process::NodeProcess;
use reskill::config::SceneConfig;
use reskill::results::eval::{self, Outcome};
use reskill::results::policy::Strategy;
use reskill::robot::skills::SkillSet;
use reskill::robot::task::Task;
use reskill_msgs::RosAction;
use reskill_msgs::reskill_msgs::{
    ExecuteTask, ExecuteTaskGoal, ExecuteTaskResult, TrainRecoveries, TrainRecoveriesGoal,
};
use ros2_client::action::{ActionClient, ActionClientQosPolicies, GoalStatusEnum};
use ros2_client::{Node, ServiceMapping};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The nodes of the set, and whether each takes `--model`.
const NODES: [(&str, bool); 6] = [
    ("reskill_sim", false),
    ("reskill_state_estimator", false),
    ("reskill_precondition_monitor", true),
    ("reskill_failure_classifier", true),
    ("reskill_skill_executor", true),
    ("reskill_recovery_trainer", true),
];

/// The graph's topics (default names) with the publishers and subscribers each has at least
/// once the set is up and matched.
const EDGES: [(&str, usize, usize); 7] = [
    ("/franka/joint_states", 1, 2),
    ("/reskill/perception/handle_pose", 1, 1),
    ("/reskill/belief", 1, 2),
    ("/reskill/symbolic_state", 1, 2),
    ("/reskill/failure_mode", 1, 1),
    ("/reskill/skill_events", 1, 1),
    ("/reskill/model", 1, 3),
];

/// How long a new action client waits for discovery to match it with its server.
const MATCH_TIMEOUT: Duration = Duration::from_secs(10);

/// Which end of a topic the cell must have.
enum Side {
    Publisher,
    Subscriber,
}

/// A topic the cell gives a set without the sim: franka_ros2's state streams, a controller that
/// takes the equilibrium pose, the handle detector.
struct CellEdge {
    topic: String,
    side: Side,
    what: &'static str,
}

impl CellEdge {
    fn missing(&self) -> String {
        match self.side {
            Side::Publisher => format!("no publisher of {} ({})", self.topic, self.what),
            Side::Subscriber => format!("nothing subscribes to {} ({})", self.topic, self.what),
        }
    }
}

/// The cell's topics under the executor's names, as the params files set them.
fn cell_edges(params: &[PathBuf]) -> anyhow::Result<Vec<CellEdge>> {
    use crate::ros::params::{CommandLine, Get, resolve};
    let cl = CommandLine {
        files: params.to_vec(),
        overrides: vec![],
    };
    let v = resolve(crate::executor::NODE, &crate::executor::declared(), &cl)?;
    let edge = |name: &str, side, what| CellEdge {
        topic: v.string(name),
        side,
        what,
    };
    Ok(vec![
        edge(
            "joint_states_topic",
            Side::Publisher,
            "the arm's joint states: is franka_bringup up on this ROS_DOMAIN_ID?",
        ),
        edge(
            "current_pose_topic",
            Side::Publisher,
            "franka_robot_state_broadcaster's measured pose",
        ),
        CellEdge {
            topic: format!("{}/joint_states", v.string("gripper_namespace")),
            side: Side::Publisher,
            what: "the gripper: is franka_gripper up?",
        },
        edge(
            "equilibrium_pose_topic",
            Side::Subscriber,
            "no controller takes the equilibrium pose: is the Cartesian impedance controller loaded and active?",
        ),
        edge("handle_pose_topic", Side::Publisher, "the handle detector"),
    ])
}

/// A node restarted more often than this is given up on.
const MAX_RESTARTS: u32 = 5;

/// What `reskill launch` was asked to do.
#[derive(Clone, Debug)]
pub struct Options {
    /// Parameter files every node gets, in order (later ones win).
    pub params: Vec<PathBuf>,
    pub model: Option<PathBuf>,
    pub no_sim: bool,
    /// Where the nodes' logs (and a trained model) go.
    pub logs: PathBuf,
    /// Train with this profile through the trainer's action first.
    pub train: Option<PathBuf>,
    /// Evaluate every strategy through the executor: seeds x episodes each.
    pub evaluate: Option<(usize, usize)>,
    /// Serve the view to Foxglove on this port (`reskill view`) beside the set.
    pub view: Option<u16>,
    /// Where the executables are.
    pub bin: PathBuf,
}

/// One node of the set, restarted when it dies.
struct Supervised {
    exe: &'static str,
    args: Vec<String>,
    log: PathBuf,
    process: Option<NodeProcess>,
    restarts: u32,
}

impl Supervised {
    fn spawn(&mut self, bin: &Path) -> anyhow::Result<()> {
        let exe = bin.join(self.exe);
        let p = NodeProcess::start_logged(&exe, &self.args, &[], Some(&self.log)).map_err(|e| {
            anyhow::anyhow!(
                "{}: {e} (build it with cargo build --release)",
                exe.display()
            )
        })?;
        self.process = Some(p);
        Ok(())
    }
}

/// The running node set.
pub struct NodeSet {
    nodes: Vec<Supervised>,
    bin: PathBuf,
    node: Node,
}

impl NodeSet {
    /// Starts the set of `opts`.
    pub fn start(opts: &Options) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&opts.logs)
            .map_err(|e| anyhow::anyhow!("logs {}: {e}", opts.logs.display()))?;
        for p in &opts.params {
            anyhow::ensure!(p.is_file(), "params: no file {}", p.display());
        }
        if let Some(m) = &opts.model {
            model_watch::load(m, "", "").map_err(|e| anyhow::anyhow!("--model: {e}"))?;
        }
        let mut nodes = Vec::new();
        for (exe, takes_model) in NODES {
            if opts.no_sim && exe == "reskill_sim" {
                continue;
            }
            let mut args = Vec::new();
            for p in &opts.params {
                args.push("--params".to_string());
                args.push(p.display().to_string());
            }
            if let (true, Some(m)) = (takes_model, &opts.model) {
                args.push("--model".into());
                args.push(std::path::absolute(m)?.display().to_string());
            }
            let log = opts.logs.join(format!("{exe}.log"));
            let _ = std::fs::remove_file(&log);
            let mut s = Supervised {
                exe,
                args,
                log,
                process: None,
                restarts: 0,
            };
            s.spawn(&opts.bin)?;
            nodes.push(s);
        }
        if let Some(port) = opts.view {
            let mut s = Supervised {
                exe: "reskill_view",
                args: vec!["--port".into(), port.to_string()],
                log: opts.logs.join("reskill_view.log"),
                process: None,
                restarts: 0,
            };
            s.spawn(&opts.bin)?;
            nodes.push(s);
        }
        let context = ros::context()?;
        let mut node = ros::node(&context, "reskill_launch", &Default::default(), |_, _| {
            Ok(())
        })?;
        ros::spin(&mut node)?;
        Ok(NodeSet {
            nodes,
            bin: opts.bin.clone(),
            node,
        })
    }

    /// Restarts the nodes that died, saying so; fails once one has died too often.
    pub fn watch(&mut self) -> anyhow::Result<()> {
        for s in &mut self.nodes {
            let Some(p) = &mut s.process else { continue };
            let Ok(Some(status)) = p.try_wait() else {
                continue;
            };
            anyhow::ensure!(
                s.restarts < MAX_RESTARTS,
                "{} died {} times ({status}); see {}",
                s.exe,
                s.restarts + 1,
                s.log.display()
            );
            s.restarts += 1;
            eprintln!(
                "[reskill_launch] {} exited ({status}); restarting it (log {})",
                s.exe,
                s.log.display()
            );
            s.spawn(&self.bin)?;
        }
        Ok(())
    }

    /// The topics not yet matched, as "topic (publishers/needed, subscribers/needed)", and
    /// with `cell` (--no-sim) what the cell does not give yet.
    fn unmatched(&self, cell: Option<&[CellEdge]>) -> Vec<String> {
        let mut left: Vec<String> = EDGES
            .iter()
            .filter(|(t, _, _)| !(cell.is_some() && *t == "/reskill/perception/handle_pose"))
            .filter_map(|&(t, p, s)| {
                let (np, ns) = (
                    self.node.publisher_count(t),
                    self.node.subscription_count(t),
                );
                (np < p || ns < s)
                    .then(|| format!("{t} ({np}/{p} publishers, {ns}/{s} subscribers)"))
            })
            .collect();
        for e in cell.unwrap_or_default() {
            let found = match e.side {
                Side::Publisher => self.node.publisher_count(&e.topic),
                Side::Subscriber => self.node.subscription_count(&e.topic),
            };
            if found == 0 {
                left.push(e.missing());
            }
        }
        left
    }

    /// Waits up to `wait` until every node is up and the graph matched (with --no-sim, the
    /// cell's topics too: the pre-flight), restarting nodes that die.
    pub fn wait_until_matched(
        &mut self,
        opts: &Options,
        wait: Duration,
        stop: &AtomicBool,
    ) -> anyhow::Result<()> {
        let cell = if opts.no_sim {
            Some(cell_edges(&opts.params)?)
        } else {
            None
        };
        let deadline = Instant::now() + wait;
        loop {
            self.watch()?;
            let left = self.unmatched(cell.as_deref());
            if left.is_empty() {
                return Ok(());
            }
            anyhow::ensure!(
                !stop.load(Ordering::Relaxed),
                "stopped before the set was up"
            );
            if Instant::now() > deadline {
                let what = if opts.no_sim {
                    "pre-flight (--no-sim): the cell is not ready"
                } else {
                    "not matched"
                };
                anyhow::bail!("{what} after {wait:?}: {}", left.join("; "));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Stops every node (SIGTERM, then SIGKILL after 5 s).
    pub fn stop(&mut self) {
        for s in &mut self.nodes {
            if let Some(mut p) = s.process.take() {
                let _ = p.stop(Duration::from_secs(5));
            }
        }
    }

    pub fn client<A: RosAction>(
        &mut self,
        name: &str,
    ) -> anyhow::Result<ActionClient<A::Goal, A::Result, A::Feedback>> {
        let qos = ActionClientQosPolicies {
            goal_service: ros::reliable(10),
            result_service: ros::reliable(10),
            cancel_service: ros::reliable(10),
            feedback_subscription: ros::reliable(100),
            status_subscription: ros::latched(),
        };
        let client = self
            .node
            .create_action_client(
                ServiceMapping::Enhanced,
                &ros::name(name)?,
                &A::type_name(),
                qos,
            )
            .map_err(|e| anyhow::anyhow!("action client {name}: {e:?}"))?;
        // A goal sent before discovery has matched the server is lost and sent again only 5 s
        // later (`call`): wait for the goal and result services first, a while at most.
        smol::block_on(smol::future::or(
            async {
                client.goal_client().wait_for_service(&self.node).await;
                client.result_client().wait_for_service(&self.node).await;
            },
            async {
                smol::Timer::after(MATCH_TIMEOUT).await;
            },
        ));
        Ok(client)
    }
}

impl Drop for NodeSet {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Sends `goal` and waits for its result, passing feedback to `feedback` and watching the set.
pub fn call<A: RosAction>(
    set: &mut NodeSet,
    client: &ActionClient<A::Goal, A::Result, A::Feedback>,
    goal: A::Goal,
    stop: &AtomicBool,
    mut feedback: impl FnMut(A::Feedback),
) -> anyhow::Result<(GoalStatusEnum, A::Result)>
where
    A::Goal: Clone,
{
    let name = client.name().to_string();
    // A goal sent before discovery matched the server is lost: send again every 5 s. A busy
    // server (loading a model) may answer an earlier one late, and refuse the later ones as one
    // under way: the goal is whichever it accepted. Each reply is read once from the goal
    // service and matched against every request sent (the action client's
    // receive_goal_response would discard the replies to the other requests). A reply sent
    // before the server's reply writer had matched this client is lost for good, while the goal
    // runs: the server's goal statuses (latched) name it too, so a goal they list is taken as
    // accepted rather than sent again to run twice.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut sent = Vec::new();
    let mut refused = 0;
    let goal_id = 'sent: loop {
        anyhow::ensure!(
            Instant::now() < deadline,
            "no answer from {name} within 30 s"
        );
        set.watch()?;
        sent.push(
            client
                .send_goal(goal.clone())
                .map_err(|e| anyhow::anyhow!("{name}: {e:?}"))?,
        );
        let since = Instant::now();
        while since.elapsed() < Duration::from_secs(5) {
            while let Ok(Some((reply_to, reply))) = client.goal_client().receive_response() {
                let Some((_, id)) = sent.iter().find(|(req, _)| *req == reply_to) else {
                    continue;
                };
                if reply.accepted {
                    break 'sent *id;
                }
                refused += 1;
            }
            while let Ok(Some(statuses)) = client.receive_status() {
                if let Some(s) = statuses
                    .status_list
                    .iter()
                    .find(|s| sent.iter().any(|(_, id)| *id == s.goal_info.goal_id))
                {
                    break 'sent s.goal_info.goal_id;
                }
            }
            anyhow::ensure!(
                refused < sent.len(),
                "{name} refused the goal (one is under way)"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    let mut req = client
        .request_result(goal_id)
        .map_err(|e| anyhow::anyhow!("{name}: {e:?}"))?;
    let mut asked = Instant::now();
    loop {
        while let Ok(Some(f)) = client.receive_feedback(goal_id) {
            feedback(f);
        }
        if let Ok(Some(r)) = client.receive_result(req) {
            return Ok(r);
        }
        if stop.load(Ordering::Relaxed) {
            let _ = client.cancel_goal(goal_id);
            anyhow::bail!("stopped");
        }
        set.watch()?;
        // A result request can be lost to a restarted server: ask again now and then.
        if asked.elapsed() > Duration::from_secs(10) {
            req = client
                .request_result(goal_id)
                .map_err(|e| anyhow::anyhow!("{name}: {e:?}"))?;
            asked = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Trains through `/reskill/train_recoveries` with `profile` into `out`.
pub fn train(
    set: &mut NodeSet,
    profile: &Path,
    out: &Path,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let client = set.client::<TrainRecoveries>("/reskill/train_recoveries")?;
    let goal = TrainRecoveriesGoal {
        profile: std::path::absolute(profile)?.display().to_string(),
        allocator: String::new(),
        budget: 0,
        seed: -1,
        resume: false,
        out: std::path::absolute(out)?.display().to_string(),
    };
    println!(
        "training {} with {} through /reskill/train_recoveries",
        out.display(),
        profile.display()
    );
    let (status, result) = call::<TrainRecoveries>(set, &client, goal, stop, |f| {
        let p = f.progress;
        println!(
            "  query {:>3}/{}: recovery ({}, {}) q {:.2} -> {:.2}, VoF {:.3}",
            p.budget_used, p.budget, p.failure_mode, p.target, p.q_before, p.q_after, p.vof
        );
    })?;
    anyhow::ensure!(
        status == GoalStatusEnum::Succeeded && result.success,
        "training ended {status:?}: {}",
        result.message
    );
    Ok(())
}

/// One strategy's evaluation through the nodes and in-process.
pub struct Compared {
    pub strategy: Strategy,
    pub nodes: Vec<ExecuteTaskResult>,
    /// Whether each episode through the nodes really opened the door (the judge's ground truth;
    /// the result's `success` is what the executor believed).
    pub opened: Vec<bool>,
    pub in_process: Vec<Outcome>,
}

impl Compared {
    fn rate(successes: usize, n: usize) -> f64 {
        successes as f64 / n.max(1) as f64
    }

    /// The true success rate through the nodes.
    pub fn nodes_rate(&self) -> f64 {
        Self::rate(
            self.opened.iter().filter(|&&o| o).count(),
            self.opened.len(),
        )
    }

    /// How the executor's belief about each episode's end matched the truth: (believed open,
    /// opened) counted as [[open and open, open but shut], [shut but open, shut and shut]].
    pub fn confusion(&self) -> [[usize; 2]; 2] {
        let mut c = [[0; 2]; 2];
        for (r, &opened) in self.nodes.iter().zip(&self.opened) {
            c[usize::from(!r.success)][usize::from(!opened)] += 1;
        }
        c
    }

    pub fn in_process_rate(&self) -> f64 {
        Self::rate(
            self.in_process.iter().filter(|o| o.success).count(),
            self.in_process.len(),
        )
    }

    /// The standard error of the difference of the two rates (independent samples).
    pub fn standard_error(&self) -> f64 {
        let (a, b) = (self.nodes_rate(), self.in_process_rate());
        let (n, m) = (
            self.nodes.len().max(1) as f64,
            self.in_process.len().max(1) as f64,
        );
        (a * (1.0 - a) / n + b * (1.0 - b) / m).sqrt()
    }

    /// Whether the rates differ by no more than sampling error (two standard errors, and at
    /// least one episode in either sample).
    pub fn agrees(&self) -> bool {
        let d = (self.nodes_rate() - self.in_process_rate()).abs();
        let one = 1.0 / self.nodes.len().max(1) as f64;
        d <= (2.0 * self.standard_error()).max(one) + 1e-12
    }
}

/// Runs every strategy's evaluation episodes (`seeds` x `episodes`) through
/// `/reskill/execute_task` with the model at `model`, and the same episodes in-process. With
/// `bags`, the executor records each episode there (`STRATEGY-SEED-EPISODE.mcap`).
pub fn evaluate(
    set: &mut NodeSet,
    model: &Path,
    (seeds, episodes): (usize, usize),
    bags: Option<&Path>,
    stop: &AtomicBool,
) -> anyhow::Result<Vec<Compared>> {
    let bags = match bags {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .map_err(|e| anyhow::anyhow!("--bag {}: {e}", dir.display()))?;
            Some(std::path::absolute(dir)?)
        }
        None => None,
    };
    let loaded = model_watch::load(model, "", "").map_err(|e| anyhow::anyhow!("model: {e}"))?;
    let state = &loaded.model.state;
    let scene = SceneConfig::load(&SceneConfig::default_file())?;
    let skills = SkillSet::load(&SkillSet::default_file(), &scene)?;
    let handle = scene
        .handle(&state.config.handle)
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("the scene has no handle {}", state.config.handle))?;
    let task = Task {
        scene,
        skills,
        handle,
    };
    let client = set.client::<ExecuteTask>("/reskill/execute_task")?;
    let mut judge = Judge::new(&mut set.node)?;
    let mut out = Vec::new();
    for strategy in Strategy::runnable_on(state) {
        let started = Instant::now();
        let mut nodes = Vec::new();
        let mut opened = Vec::new();
        for seed in 0..seeds as u64 {
            for i in 0..episodes as u64 {
                let goal = ExecuteTaskGoal {
                    strategy: strategy.name().into(),
                    max_skills: 0,
                    reset: true,
                    seed: eval::episode_seed(seed),
                    episode: i,
                    handle: state.config.handle.clone(),
                    sigma: state.config.sigma,
                    bag: bags.as_ref().map_or(String::new(), |d| {
                        let name = format!("{}-{seed}-{i:03}.mcap", strategy.name());
                        d.join(name).to_string_lossy().into_owned()
                    }),
                };
                // The executor follows /reskill/model: wait until it runs with this model.
                let result = loop {
                    judge.clear();
                    let (status, r) =
                        call::<ExecuteTask>(set, &client, goal.clone(), stop, |_| {})?;
                    anyhow::ensure!(
                        status == GoalStatusEnum::Succeeded || r.message.contains("no model"),
                        "{} episode {seed}/{i} ended {status:?}: {}",
                        strategy.name(),
                        r.message
                    );
                    if r.model_sha256 == loaded.info.sha256 || strategy == Strategy::OpenLoop {
                        break r;
                    }
                    // An episode run with another model is run again, into a new bag.
                    if !goal.bag.is_empty() {
                        let _ = std::fs::remove_file(&goal.bag);
                    }
                    std::thread::sleep(Duration::from_millis(200));
                };
                opened.push(judge.door_open(Duration::from_secs(20))?);
                nodes.push(result);
            }
        }
        let through_nodes = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let in_process = eval::run_strategy(&task, state, strategy, seeds, episodes, &|| {})?;
        let c = Compared {
            strategy,
            nodes,
            opened,
            in_process,
        };
        println!(
            "  {:<17} nodes {:>5.1} %  in-process {:>5.1} %  ({} episodes: {:.1} s through the nodes, {:.1} s in-process)",
            strategy.name(),
            100.0 * c.nodes_rate(),
            100.0 * c.in_process_rate(),
            c.nodes.len(),
            through_nodes,
            started.elapsed().as_secs_f64()
        );
        out.push(c);
    }
    Ok(out)
}

/// `evaluate`'s comparisons as JSON: per strategy, the episodes, both success rates and costs,
/// what the executor believed against what the judge saw,
/// the standard error of their difference and whether it is within sampling error.
pub fn json(compared: &[Compared]) -> serde_json::Value {
    let mean = |x: &mut dyn Iterator<Item = f64>, n: usize| x.sum::<f64>() / n.max(1) as f64;
    serde_json::Value::Array(
        compared
            .iter()
            .map(|c| {
                let [[oo, os], [so, ss]] = c.confusion();
                serde_json::json!({
                    "strategy": c.strategy.name(),
                    "episodes": c.nodes.len(),
                    "nodes_success": c.nodes_rate(),
                    "nodes_believed_success": Compared::rate(oo + os, c.nodes.len()),
                    "believed_vs_true": {
                        "believed_open_and_open": oo,
                        "believed_open_but_shut": os,
                        "believed_shut_but_open": so,
                        "believed_shut_and_shut": ss,
                    },
                    "in_process_success": c.in_process_rate(),
                    "standard_error": c.standard_error(),
                    "within_sampling_error": c.agrees(),
                    "nodes_cost_m": mean(&mut c.nodes.iter().map(|r| r.cost_m), c.nodes.len()),
                    "in_process_cost_m":
                        mean(&mut c.in_process.iter().map(|o| o.cost_m), c.in_process.len()),
                })
            })
            .collect(),
    )
}

/// The table of `evaluate`'s comparisons, in Markdown.
pub fn table(compared: &[Compared]) -> String {
    let mut s = String::from(
        "| strategy | success through the nodes | success in-process | nodes minus in-process | within sampling error | cost through the nodes (m) | cost in-process (m) |\n|---|---|---|---|---|---|---|\n",
    );
    for c in compared {
        let cost = c.nodes.iter().map(|r| r.cost_m).sum::<f64>() / c.nodes.len().max(1) as f64;
        let cost_in =
            c.in_process.iter().map(|o| o.cost_m).sum::<f64>() / c.in_process.len().max(1) as f64;
        s += &format!(
            "| {} | {:.1} % | {:.1} % | {:+.1} +- {:.1} points | {} | {:.2} | {:.2} |\n",
            c.strategy.name(),
            100.0 * c.nodes_rate(),
            100.0 * c.in_process_rate(),
            100.0 * (c.nodes_rate() - c.in_process_rate()),
            200.0 * c.standard_error(),
            if c.agrees() { "yes" } else { "no" },
            cost,
            cost_in
        );
    }
    s
}

/// What the executor believed at each episode's end through the nodes against the truth, in
/// Markdown.
pub fn confusion_table(compared: &[Compared]) -> String {
    let mut s = String::from(
        "| strategy | believed open, opened | believed open, shut | believed shut, opened | believed shut, shut | believed success | true success |\n|---|---|---|---|---|---|---|\n",
    );
    for c in compared {
        let [[oo, os], [so, ss]] = c.confusion();
        s += &format!(
            "| {} | {oo} | {os} | {so} | {ss} | {:.1} % | {:.1} % |\n",
            c.strategy.name(),
            100.0 * Compared::rate(oo + os, c.nodes.len()),
            100.0 * c.nodes_rate(),
        );
    }
    s
}
