//! A node run as a child process: it is stopped when its handle is dropped and, on Linux, killed
//! when the process that started it dies, so no node outlives what started it.

use std::ffi::OsStr;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

pub struct NodeProcess {
    child: Child,
}

impl NodeProcess {
    /// Starts `exe ARGS` with `env` added to this process's environment.
    pub fn start<S: AsRef<OsStr>>(
        exe: &Path,
        args: &[S],
        env: &[(&str, String)],
    ) -> std::io::Result<Self> {
        Self::start_logged(exe, args, env, None)
    }

    /// As [`NodeProcess::start`], with stdout and stderr appended to `log` when given.
    pub fn start_logged<S: AsRef<OsStr>>(
        exe: &Path,
        args: &[S],
        env: &[(&str, String)],
        log: Option<&Path>,
    ) -> std::io::Result<Self> {
        let mut cmd = Command::new(exe);
        cmd.args(args).stdin(Stdio::null());
        if let Some(log) = log {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(log)?;
            cmd.stdout(file.try_clone()?).stderr(file);
        }
        for (k, v) in env {
            cmd.env(k, v);
        }
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        Ok(NodeProcess {
            child: cmd.spawn()?,
        })
    }

    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// The exit status, if the node has ended.
    pub fn try_wait(&mut self) -> std::io::Result<Option<ExitStatus>> {
        self.child.try_wait()
    }

    /// Asks the node to stop (SIGTERM), then kills it if it has not stopped after `grace`.
    pub fn stop(&mut self, grace: Duration) -> std::io::Result<ExitStatus> {
        if let Some(status) = self.child.try_wait()? {
            return Ok(status);
        }
        // SAFETY: signalling our own child by its pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.child.kill()?;
        self.child.wait()
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.stop(Duration::from_secs(2));
    }
}
