//! Speed of the simulator: physics steps per CPU second, real-time factor, CPU time per
//! open-loop episode, speed-up across threads and peak memory.

use crate::config::{HandleVariant, SceneConfig};
use crate::results::rollout;
use crate::robot::sim::SimError;
use crate::robot::skills::SkillSet;
use serde::Serialize;
use std::time::Instant;

/// Runs `f` on a pool of `threads` worker threads: the benchmark's and the determinism tests'
/// way of comparing thread counts.
pub fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool of a positive size can be built")
        .install(f)
}

/// CPU time used by this process so far (s) and its peak resident memory (MiB).
pub fn process_usage() -> (f64, f64) {
    // SAFETY: getrusage writes into the zeroed struct it is given and reads nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    if rc != 0 {
        return (0.0, 0.0);
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (
        secs(u.ru_utime) + secs(u.ru_stime),
        u.ru_maxrss as f64 / 1024.0,
    )
}

/// Measured speed of the simulator.
#[derive(Clone, Debug, Serialize)]
pub struct SimBench {
    pub episodes: u64,
    pub physics_dt_s: f64,
    pub steps_per_cpu_second: f64,
    /// Simulated seconds per CPU second on one thread.
    pub real_time_factor: f64,
    pub cpu_s_per_episode: f64,
    /// Wall-clock speed-up of the same episodes on `threads` threads over one thread.
    pub threads: usize,
    pub parallel_speedup: f64,
    pub peak_rss_mib: f64,
}

/// Runs `episodes` noise-free open-loop episodes on one thread, then again on `threads`.
pub fn sim(
    scene: &SceneConfig,
    skills: &SkillSet,
    handle: &HandleVariant,
    episodes: u64,
    threads: usize,
) -> Result<SimBench, SimError> {
    let run = |n: usize| -> Result<(f64, f64, f64), SimError> {
        let (cpu0, _) = process_usage();
        let start = Instant::now();
        let eps = on_threads(n, || {
            rollout::open_loop(scene, skills, handle, 0.0, 1, episodes, &|| {})
        })?;
        let wall = start.elapsed().as_secs_f64();
        let (cpu1, _) = process_usage();
        let sim_time: f64 = eps.iter().map(|e| e.sim_time_s).sum();
        Ok((cpu1 - cpu0, wall, sim_time))
    };
    let (cpu, wall1, sim_time) = run(1)?;
    let (_, wall_n, _) = run(threads)?;
    let steps = sim_time / scene.physics.dt;
    Ok(SimBench {
        episodes,
        physics_dt_s: scene.physics.dt,
        steps_per_cpu_second: steps / cpu,
        real_time_factor: sim_time / cpu,
        cpu_s_per_episode: cpu / episodes as f64,
        threads,
        parallel_speedup: wall1 / wall_n,
        peak_rss_mib: process_usage().1,
    })
}
