//! Equilibrium poses stamped ahead of sim time, kept until their stamps: in lockstep a commander
//! whose targets are known ahead (an open-loop skill) sends several control periods per round
//! trip, and each target still applies at the step it was meant for, as a trajectory's points
//! apply at their times.

use std::collections::VecDeque;

/// The poses waiting for their stamps, in stamp order.
pub struct Schedule<P> {
    poses: VecDeque<(i64, P)>,
}

impl<P> Default for Schedule<P> {
    fn default() -> Self {
        Schedule {
            poses: VecDeque::new(),
        }
    }
}

impl<P> Schedule<P> {
    /// Keeps `pose` for `stamp` (ns). It replaces every pose kept for that instant or later: the
    /// commander changed its plan from there (a stop holds the arm where it is).
    pub fn keep(&mut self, stamp: i64, pose: P) {
        while self.poses.back().is_some_and(|(s, _)| *s >= stamp) {
            self.poses.pop_back();
        }
        self.poses.push_back((stamp, pose));
    }

    /// Drops every pose kept for an instant after `stamp` (ns): a pose for `stamp` came, which
    /// rules from there.
    pub fn supersede(&mut self, stamp: i64) {
        while self.poses.back().is_some_and(|(s, _)| *s > stamp) {
            self.poses.pop_back();
        }
    }

    /// The latest pose due at `now_ns`, taking it and every earlier one.
    pub fn due(&mut self, now_ns: i64) -> Option<P> {
        let mut due = None;
        while self.poses.front().is_some_and(|(s, _)| *s <= now_ns) {
            due = self.poses.pop_front().map(|(_, p)| p);
        }
        due
    }

    pub fn clear(&mut self) {
        self.poses.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::Schedule;

    #[test]
    fn each_pose_applies_at_its_stamp_and_not_before() {
        let mut s = Schedule::default();
        for k in 1..=3 {
            s.keep(20 * k, k);
        }
        assert_eq!(s.due(19), None);
        assert_eq!(s.due(20), Some(1));
        assert_eq!(s.due(20), None);
        // A step that passes two stamps applies the later one.
        assert_eq!(s.due(65), Some(3));
        assert_eq!(s.due(1000), None);
    }

    #[test]
    fn a_pose_replaces_those_kept_for_its_instant_or_later() {
        let mut s = Schedule::default();
        for k in 1..=4 {
            s.keep(20 * k, k);
        }
        s.keep(40, 10);
        assert_eq!(s.due(40), Some(10));
        assert_eq!(s.due(1000), None);
        for k in 1..=4 {
            s.keep(20 * k, k);
        }
        // A pose applied at once, for an instant already reached, drops the plan after it.
        s.supersede(30);
        assert_eq!(s.due(1000), Some(1));
    }
}
