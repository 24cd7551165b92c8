//! What the integration tests share: running the `reskill` binary and checking how it refuses
//! bad input.

use std::ffi::OsStr;
use std::process::{Command, Output};

/// Runs `reskill ARGS...` to completion.
pub fn reskill<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reskill"))
        .args(args)
        .output()
        .expect("reskill runs")
}

/// Bad input: exit status 2 and a message holding every needle, without a panic.
pub fn assert_input_error(o: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks `{n}`: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}
