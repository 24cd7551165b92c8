//! Which samples of a stream of stamped state count, for the nodes whose time is the state's
//! stamps (the skill executor's robot time, the state estimator's clock).

/// How far a sample's stamp may run ahead of the one before it in its stream (ns): the streams
/// come at tens of Hz or more, so a longer step is a stamp from another clock, unless the next
/// sample goes on from it.
const MAX_STAMP_STEP_NS: i64 = 1_000_000_000;

/// Which samples of a state stream count. A sample is taken when it goes on from the latest one
/// taken (later, and by at most `MAX_STAMP_STEP_NS`) or from the one refused just before it
/// (the stream's clock moved: a new sim, a consumer that fell behind its queue). So a single
/// stale, duplicate or future-stamped sample (another publisher's, a replayed one) never moves
/// the time, nor a sample with values that are not finite, while a stream whose clock jumped is
/// followed from its second sample on.
#[derive(Clone, Copy, Debug, Default)]
pub struct Admission {
    latest_ns: Option<i64>,
    /// The stamp of the sample refused just before, if it was refused for its stamp.
    refused_ns: Option<i64>,
    pub stale: u64,
    pub future: u64,
    pub malformed: u64,
}

impl Admission {
    /// Whether the sample stamped `ns` with values `finite` is taken (and then the latest).
    pub fn admit(&mut self, ns: i64, finite: bool) -> bool {
        if !finite {
            self.malformed += 1;
            return false;
        }
        let goes_on =
            |from: Option<i64>| from.is_none_or(|t| ns > t && ns - t <= MAX_STAMP_STEP_NS);
        if goes_on(self.latest_ns) || (self.refused_ns.is_some() && goes_on(self.refused_ns)) {
            self.latest_ns = Some(ns);
            self.refused_ns = None;
            return true;
        }
        if self.latest_ns.is_some_and(|t| ns <= t) {
            self.stale += 1;
        } else {
            self.future += 1;
        }
        self.refused_ns = Some(ns);
        false
    }

    pub fn refused(&self) -> u64 {
        self.stale + self.future + self.malformed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lone_stale_duplicate_future_or_malformed_sample_is_refused_and_a_moved_clock_followed() {
        let s = |k: i64| k * 1_000_000; // ms
        let mut a = Admission::default();
        assert!(a.admit(s(5000), true), "the first sample");
        assert!(a.admit(s(5001), true));
        assert!(!a.admit(s(5001), true), "a duplicate");
        assert!(!a.admit(s(4000), true), "a stale sample");
        assert!(!a.admit(s(9000), true), "a future-stamped one");
        assert!(!a.admit(s(5002), false), "not finite");
        assert!(a.admit(s(5900), true), "within a second of the latest");
        assert_eq!((a.stale, a.future, a.malformed), (2, 1, 1));
        // The stream's clock went back (a new sim): followed from its second sample.
        assert!(!a.admit(s(100), true));
        assert!(a.admit(s(101), true));
        assert!(
            !a.admit(s(5901), true),
            "the old clock's next sample is now ahead"
        );
        assert!(a.admit(s(102), true));
        // A consumer that fell behind finds its queue seconds on: followed likewise.
        assert!(!a.admit(s(4000), true));
        assert!(a.admit(s(4001), true));
        assert_eq!(a.refused(), 7);
    }
}
