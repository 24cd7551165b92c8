//! std_srvs: `Trigger`.

use serde::{Deserialize, Serialize};

/// std_srvs/srv/Trigger.
pub struct Trigger;

/// Empty in ROS: the field is rosidl's placeholder (see the crate docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}

impl crate::RosService for Trigger {
    type Request = TriggerRequest;
    type Response = TriggerResponse;
    const PACKAGE: &'static str = "std_srvs";
    const NAME: &'static str = "Trigger";
}

crate::parts!(TriggerRequest, TriggerResponse);
