//! rosgraph_msgs: the simulated time on `/clock`.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

// `Time` has no `Default`.
impl Default for Clock {
    fn default() -> Self {
        Self { clock: Time::ZERO }
    }
}

crate::messages!("rosgraph_msgs": Clock = "Clock");
