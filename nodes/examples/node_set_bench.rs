//! The node set's latencies, from a Rust peer (benches/node_set.py has RSS and CPU):
//!
//!   cargo run --release -p reskill_nodes --example node_set_bench -- MODEL [EPISODES]
//!
//! It launches the set with MODEL in lockstep (config/evaluation.yaml) on ROS domain 179 and
//! runs learned episodes at sigma 2 cm through /reskill/execute_task, timing on arrival here:
//! every belief to the symbolic state of the same stamp (the monitor's turn), and every failure
//! the executor acted on, from the symbolic state that judged it to the first equilibrium pose
//! after the executor's feedback naming the recovery (the classifier's and the executor's turn);
//! and the wall time per control period, apart from the gaps between episodes.

use reskill_msgs::RosType;
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::reskill_msgs::{Belief, ExecuteTask, ExecuteTaskGoal, SymbolicState};
use reskill_nodes::launch::{self, NodeSet, Options};
use reskill_nodes::ros;
use reskill_nodes::ros::model_watch::subscribe;
use reskill_nodes::ros::wake::Wake;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Arrival times here: of beliefs and symbolic states by stamp (ns), of failures' symbolic
/// states by stamp, and of equilibrium poses.
#[derive(Default)]
struct Arrivals {
    beliefs: HashMap<i64, Instant>,
    symbolic: HashMap<i64, Instant>,
    poses: Vec<Instant>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn report(what: &str, mut xs: Vec<f64>) {
    xs.sort_by(f64::total_cmp);
    if xs.is_empty() {
        println!("{what}: none");
        return;
    }
    println!(
        "{what} ({} samples): p50 {:.2} ms, p99 {:.2} ms",
        xs.len(),
        1e3 * quantile(&xs, 0.5),
        1e3 * quantile(&xs, 0.99)
    );
}

fn main() -> anyhow::Result<()> {
    // SAFETY: before any thread starts.
    unsafe {
        std::env::set_var("ROS_DOMAIN_ID", "89");
        std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
        std::env::set_var("RUST_LOG", "error");
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model = PathBuf::from(
        args.first()
            .ok_or_else(|| anyhow::anyhow!("usage: node_set_bench MODEL [EPISODES]"))?,
    );
    let episodes: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let config = reskill::config::default_dir();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let opts = Options {
        params: vec![
            config.join("sim.yaml"),
            config.join("nodes.yaml"),
            config.join("evaluation.yaml"),
        ],
        model: Some(model),
        no_sim: false,
        logs: root.join("target/bench-node-set"),
        train: None,
        evaluate: None,
        view: None,
        bin: root.join("target/release"),
    };
    let stop = AtomicBool::new(false);
    let mut set = NodeSet::start(&opts)?;
    set.wait_until_matched(&opts, std::time::Duration::from_secs(60), &stop)?;

    let arrivals = Arc::new(Mutex::new(Arrivals::default()));
    let done = Arc::new(AtomicBool::new(false));
    let watcher = {
        let context = ros::context()?;
        let mut node = ros::node(
            &context,
            "reskill_latency_peer",
            &Default::default(),
            |_, _| Ok(()),
        )?;
        ros::spin(&mut node)?;
        let qos = ros::reliable(10_000);
        let mut beliefs = subscribe::<Belief>(
            &mut node,
            "/reskill/belief",
            Belief::type_name(),
            qos.clone(),
        )?;
        let mut symbolic = subscribe::<SymbolicState>(
            &mut node,
            "/reskill/symbolic_state",
            SymbolicState::type_name(),
            qos.clone(),
        )?;
        let mut poses = subscribe::<PoseStamped>(
            &mut node,
            "/cartesian_impedance_example_controller/equilibrium_pose",
            PoseStamped::type_name(),
            qos,
        )?;
        // Woken by what it times, so that the peer costs the set no more than it must.
        let mut wake = Wake::new()?;
        wake.watch(&mut beliefs)?;
        wake.watch(&mut symbolic)?;
        wake.watch(&mut poses)?;
        let (arrivals, done) = (arrivals.clone(), done.clone());
        std::thread::spawn(move || {
            let _node = node;
            while !done.load(Ordering::Relaxed) {
                let mut any = false;
                while let Ok(Some((b, _))) = beliefs.take() {
                    let t = Instant::now();
                    arrivals
                        .lock()
                        .unwrap()
                        .beliefs
                        .insert(b.header.stamp.to_nanos(), t);
                    any = true;
                }
                while let Ok(Some((s, _))) = symbolic.take() {
                    let t = Instant::now();
                    arrivals
                        .lock()
                        .unwrap()
                        .symbolic
                        .insert(s.header.stamp.to_nanos(), t);
                    any = true;
                }
                while let Ok(Some(_)) = poses.take() {
                    let t = Instant::now();
                    arrivals.lock().unwrap().poses.push(t);
                    any = true;
                }
                if !any {
                    wake.wait(Duration::from_millis(10));
                }
            }
        })
    };
    std::thread::sleep(Duration::from_secs(2));
    let client = set.client::<ExecuteTask>("/reskill/execute_task")?;
    let mut decisions = Vec::new();
    let started = Instant::now();
    for i in 0..episodes {
        let goal = ExecuteTaskGoal {
            strategy: "learned".into(),
            max_skills: 0,
            reset: true,
            seed: 11,
            episode: i,
            handle: String::new(),
            sigma: 0.02,
            bag: String::new(),
        };
        launch::call::<ExecuteTask>(&mut set, &client, goal, &stop, |f| {
            if f.failure_mode >= 0 {
                decisions.push((Instant::now(), f.symbolic_state.header.stamp.to_nanos()));
            }
        })?;
    }
    let wall = started.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200));
    done.store(true, Ordering::Relaxed);
    let _ = watcher.join();
    let a = arrivals.lock().unwrap();
    let judged: Vec<f64> = a
        .beliefs
        .iter()
        .filter_map(|(stamp, t)| {
            a.symbolic
                .get(stamp)
                .map(|s| s.duration_since(*t).as_secs_f64())
        })
        .collect();
    report("belief in -> symbolic state out", judged);
    let recovery: Vec<f64> = decisions
        .iter()
        .filter_map(|(fed, stamp)| {
            let judged = a.symbolic.get(stamp)?;
            let first = a.poses.iter().find(|p| *p > fed)?;
            Some(first.duration_since(*judged).as_secs_f64())
        })
        .collect();
    report("failure state -> recovery command", recovery);
    // Where the wall time went: the commanded control periods (one equilibrium pose each), and
    // the gaps of over 20 ms between them, which are the episodes' resets, goals and results.
    let gaps: Vec<f64> = a
        .poses
        .windows(2)
        .map(|w| w[1].duration_since(w[0]).as_secs_f64())
        .filter(|&g| g > 0.02)
        .collect();
    let between: f64 = gaps.iter().sum();
    let periods = a.poses.len();
    if let (Some(first), Some(last)) = (a.poses.first(), a.poses.last()) {
        let span = last.duration_since(*first).as_secs_f64() - between;
        println!(
            "{periods} control periods in {span:.1} s ({:.0} us each); {} gaps over 20 ms, {between:.1} s in all",
            1e6 * span / periods as f64,
            gaps.len()
        );
    }
    println!(
        "{episodes} learned episodes through the nodes in {wall:.1} s ({:.0} episodes/min)",
        60.0 * episodes as f64 / wall
    );
    set.stop();
    Ok(())
}
