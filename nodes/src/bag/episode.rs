//! The skill executor's bags of its episodes (an `ExecuteTask` goal's `bag`): every topic
//! `reskill record` knows ([`record::TOPICS`]: the arm's commands and states, perception, the
//! belief, the symbolic state, the failure mode, the skill events, the ground truth, the robot
//! model, the frames and the markers), from before the episode's reset to its end, with the
//! episode's facts in the bag's metadata (`custom_data`).
//!
//! A recorder thread with its own node subscribes at the first goal with a bag and waits until
//! it knows the publishers the episode needs; it then stays subscribed, so a later episode's
//! bag starts at once.

use crate::bag::record::{self, Recorder, Recording};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

/// Topics whose publishers an episode cannot do without, waited for before the first bag.
const NEEDED: [&str; 4] = [
    "/franka/joint_states",
    "/franka_robot_state_broadcaster/current_pose",
    "/reskill/belief",
    "/reskill/symbolic_state",
];

/// How long the first bag waits for the publishers, and then for the subscriptions to match.
const DISCOVERY: Duration = Duration::from_secs(10);
const SETTLE: Duration = Duration::from_millis(500);

/// In-flight messages a finished episode still takes before its bag is closed.
const LINGER: Duration = Duration::from_millis(300);

enum Command {
    Start(PathBuf),
    Finish(Vec<(String, String)>),
}

/// The recorder thread, driven by the executor's worker.
pub struct EpisodeBags {
    commands: Sender<Command>,
    replies: Receiver<Result<String, String>>,
}

impl EpisodeBags {
    pub fn spawn() -> Self {
        let (commands, rx) = channel();
        let (tx, replies) = channel();
        std::thread::spawn(move || serve(rx, tx));
        EpisodeBags { commands, replies }
    }

    fn ask(&self, command: Command) -> Result<String, String> {
        self.commands
            .send(command)
            .map_err(|_| "the bag recorder has stopped".to_string())?;
        self.replies
            .recv()
            .map_err(|_| "the bag recorder has stopped".to_string())?
    }

    /// Starts recording into a new bag at `path`.
    pub fn start(&self, path: PathBuf) -> Result<(), String> {
        self.ask(Command::Start(path)).map(|_| ())
    }

    /// Closes the bag with the episode's `facts`; what it holds.
    pub fn finish(&self, facts: Vec<(String, String)>) -> Result<String, String> {
        self.ask(Command::Finish(facts))
    }
}

fn serve(commands: Receiver<Command>, replies: Sender<Result<String, String>>) {
    let mut recorder: Option<Recorder> = None;
    let mut recording: Option<(PathBuf, Recording)> = None;
    // A write that failed mid-episode, said when the episode ends.
    let mut broken: Option<String> = None;
    loop {
        let idle = match &mut recorder {
            Some(r) => match r.drain(recording.as_mut().map(|(_, b)| b)) {
                Ok(any) => !any,
                Err(e) => {
                    if let Some((path, _)) = recording.take() {
                        broken = Some(bag_error(&path, &e));
                    }
                    true
                }
            },
            None => true,
        };
        let command = if idle {
            match commands.recv_timeout(Duration::from_millis(1)) {
                Ok(c) => Some(c),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
                Err(_) => return,
            }
        } else {
            commands.try_recv().ok()
        };
        let reply = match command {
            None => continue,
            Some(Command::Start(path)) => start(&mut recorder, &path).map(|bag| {
                broken = None;
                recording = Some((path, bag));
                String::new()
            }),
            Some(Command::Finish(facts)) => match (recording.take(), &mut recorder) {
                (Some((path, bag)), Some(r)) => finish(r, path, bag, facts),
                _ => Err(broken
                    .take()
                    .unwrap_or_else(|| "no bag is being recorded".into())),
            },
        };
        if replies.send(reply).is_err() {
            return;
        }
    }
}

/// What went wrong with the bag at `path`, for the episode's result.
fn bag_error(path: &std::path::Path, e: &anyhow::Error) -> String {
    format!("bag {}: {}", path.display(), reskill::cli::error_message(e))
}

fn start(recorder: &mut Option<Recorder>, path: &std::path::Path) -> Result<Recording, String> {
    let why = |e: anyhow::Error| bag_error(path, &e);
    if recorder.is_none() {
        let r = Recorder::new("reskill_skill_executor_recorder", &record::TOPICS).map_err(why)?;
        let deadline = Instant::now() + DISCOVERY;
        while !r.unpublished(&NEEDED).is_empty() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
        let missing = r.unpublished(&NEEDED);
        if !missing.is_empty() {
            return Err(format!(
                "bag {}: no publisher of {} after {} s",
                path.display(),
                missing.join(", "),
                DISCOVERY.as_secs()
            ));
        }
        std::thread::sleep(SETTLE);
        *recorder = Some(r);
    }
    // What arrived before the episode belongs to none, but for what latched topics last sent.
    let mut bag = Recording::create(path, &record::TOPICS).map_err(why)?;
    if let Some(r) = recorder {
        let _ = r.drain(None);
        r.write_latched(&mut bag).map_err(why)?;
    }
    Ok(bag)
}

fn finish(
    recorder: &mut Recorder,
    path: PathBuf,
    mut bag: Recording,
    facts: Vec<(String, String)>,
) -> Result<String, String> {
    let why = |e: anyhow::Error| bag_error(&path, &e);
    let until = Instant::now() + LINGER;
    while Instant::now() < until {
        if !recorder.drain(Some(&mut bag)).map_err(why)? {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    for (k, v) in &facts {
        bag.set_custom(k, v);
    }
    let counts = bag.finish().map_err(why)?;
    let total: u64 = counts.iter().map(|(_, n)| n).sum();
    Ok(format!("{total} messages in {}", path.display()))
}
