//! The 18-D world state that preconditions, failure modes and recoveries are learned over.
//!
//! Layout (all in the robot base frame, metres and radians):
//!
//! | index | name | meaning |
//! |---|---|---|
//! | 0-6 | `q1`..`q7` | arm joint angles |
//! | 7 | `gripper` | finger opening (sum of both fingers) |
//! | 8-10 | `tcp_x`, `tcp_y`, `tcp_z` | tool centre point position |
//! | 11-13 | `handle_x`, `handle_y`, `handle_z` | the handle's grasp point |
//! | 14 | `handle_angle` | handle rotation (0 at rest, positive toward unlatching) |
//! | 15 | `hinge_angle` | door opening (0 shut) |
//! | 16 | `door_yaw` | yaw of the door's closed plane about the vertical |
//! | 17 | `tcp_roll` | TCP rotation about the door normal, relative to a level grasp |

use serde::{Deserialize, Serialize};

/// Number of state dimensions.
pub const DIM: usize = 18;

/// Names of the state dimensions, in layout order.
pub const NAMES: [&str; DIM] = [
    "q1",
    "q2",
    "q3",
    "q4",
    "q5",
    "q6",
    "q7",
    "gripper",
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "handle_x",
    "handle_y",
    "handle_z",
    "handle_angle",
    "hinge_angle",
    "door_yaw",
    "tcp_roll",
];

pub const JOINTS: usize = 0;
pub const GRIPPER: usize = 7;
pub const TCP: usize = 8;
pub const HANDLE: usize = 11;
pub const HANDLE_ANGLE: usize = 14;
pub const HINGE_ANGLE: usize = 15;
pub const DOOR_YAW: usize = 16;
pub const TCP_ROLL: usize = 17;

/// A world state vector with the layout above.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldState(pub [f64; DIM]);

impl WorldState {
    pub fn joints(&self) -> [f64; 7] {
        let mut q = [0.0; 7];
        q.copy_from_slice(&self.0[JOINTS..JOINTS + 7]);
        q
    }

    pub fn gripper(&self) -> f64 {
        self.0[GRIPPER]
    }

    pub fn tcp(&self) -> [f64; 3] {
        [self.0[TCP], self.0[TCP + 1], self.0[TCP + 2]]
    }

    pub fn handle(&self) -> [f64; 3] {
        [self.0[HANDLE], self.0[HANDLE + 1], self.0[HANDLE + 2]]
    }

    pub fn handle_angle(&self) -> f64 {
        self.0[HANDLE_ANGLE]
    }

    pub fn hinge_angle(&self) -> f64 {
        self.0[HINGE_ANGLE]
    }

    /// The state as named values, for JSON output and logs.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        NAMES.iter().copied().zip(self.0.iter().copied()).collect()
    }
}
