//! ROS 2 actions served by polling from a node's own loop: goal responses, feedback, results
//! for whoever asks (also after the goal ended), cancel requests and the goal status topic, on
//! ros2-client's action server.

use crate::ros;
use crate::ros::wake::Wake;
use reskill_msgs::RosAction;
use reskill_msgs::builtin_interfaces::Time;
use ros2_client::action::{
    ActionServer, ActionServerQosPolicies, GetResultResponse, GoalId, GoalInfo, GoalStatusEnum,
    SendGoalResponse,
};
use ros2_client::action_msgs::{
    CancelGoalResponse, CancelGoalResponseEnum, GoalStatus, GoalStatusArray,
};
use ros2_client::{Node, RmwRequestId, ServiceMapping};

/// A goal as it arrives.
pub enum Arrival<G> {
    Accepted(GoalInfo, G),
    /// Another goal is under way.
    Rejected,
}

/// How many ended goals keep their results for late result requests: a request for an older
/// one is answered at once with STATUS_UNKNOWN, as rclcpp answers a goal it no longer knows.
const ENDED_KEPT: usize = 64;

/// An action server driven by polling, one goal executing at a time, with the goals it has
/// ended (the last [`ENDED_KEPT`], for late result requests).
pub struct Goals<A: RosAction> {
    pub server: ActionServer<A::Goal, A::Result, A::Feedback>,
    /// Result requests waiting for their goal to end.
    waiting: Vec<(RmwRequestId, GoalId)>,
    /// Goals that ended, with their result (the last few, for late result requests).
    ended: Vec<(GoalInfo, GoalStatusEnum, A::Result)>,
}

/// The services' history is deep enough for a storm of goals: a reliable reply writer drops a
/// reply when its history is full of replies not yet acknowledged (seen: eight goals sent at
/// once, five never answered).
fn action_qos() -> ActionServerQosPolicies {
    ActionServerQosPolicies {
        goal_service: ros::reliable(100),
        result_service: ros::reliable(100),
        cancel_service: ros::reliable(100),
        feedback_publisher: ros::reliable(10),
        status_publisher: ros::latched(),
    }
}

impl<A: RosAction> Goals<A> {
    /// Serves action `name` (absolute).
    pub fn new(node: &mut Node, name: &str) -> anyhow::Result<Self> {
        let server = node
            .create_action_server(
                ServiceMapping::Enhanced,
                &ros::name(name)?,
                &A::type_name(),
                action_qos(),
            )
            .map_err(|e| anyhow::anyhow!("action {name}: {e:?}"))?;
        Ok(Goals {
            server,
            waiting: vec![],
            ended: vec![],
        })
    }

    /// Wakes `wake` when a goal, a cancel request or a result request comes.
    pub fn watch(&mut self, wake: &mut Wake) -> std::io::Result<()> {
        wake.watch(self.server.goal_server())?;
        wake.watch(self.server.cancel_server())?;
        wake.watch(self.server.result_server())
    }

    /// The next goal that arrived: accepted, or rejected when `busy` (one goal at a time).
    pub fn next_goal(&mut self, busy: bool) -> Option<Arrival<A::Goal>> {
        let (id, g) = self.server.receive_goal().ok()??;
        let info = GoalInfo {
            goal_id: g.goal_id,
            stamp: Time::now(),
        };
        self.respond(id, !busy, info.stamp);
        Some(if busy {
            Arrival::Rejected
        } else {
            Arrival::Accepted(info, g.goal)
        })
    }

    pub fn respond(&self, id: RmwRequestId, accepted: bool, stamp: Time) {
        let _ = self
            .server
            .send_goal_response(id, SendGoalResponse { accepted, stamp });
    }

    pub fn feedback(&self, goal: GoalId, feedback: A::Feedback) {
        let _ = self.server.send_feedback(goal, feedback);
    }

    /// Ends goal `info` with `status` and `result`, answering whoever asked for it.
    pub fn end(&mut self, info: GoalInfo, status: GoalStatusEnum, result: A::Result) {
        self.ended.push((info, status, result));
        if self.ended.len() > ENDED_KEPT {
            self.ended.remove(0);
        }
        self.answer_waiting();
        self.statuses(None);
    }

    fn answer_waiting(&mut self) {
        let ended = &self.ended;
        let server = &self.server;
        self.waiting.retain(|(req, goal)| {
            match ended.iter().find(|(info, ..)| info.goal_id == *goal) {
                Some((_, status, result)) => {
                    let _ = server.send_result(
                        *req,
                        GetResultResponse {
                            status: *status,
                            result: result.clone(),
                        },
                    );
                    false
                }
                None => true,
            }
        });
    }

    /// Answers cancel requests (true when one names the `active` goal) and takes result
    /// requests, answering those whose goal has ended.
    pub fn serve(&mut self, active: Option<&GoalInfo>) -> bool {
        let mut cancel = false;
        while let Ok(Some((req, c))) = self.server.receive_cancel_request() {
            let hit = active.filter(|info| cancel_names(&c, &info.goal_id));
            let (return_code, goals_canceling) = match hit {
                Some(info) => (CancelGoalResponseEnum::None, vec![info.clone()]),
                None => (CancelGoalResponseEnum::UnknownGoal, vec![]),
            };
            cancel |= hit.is_some();
            let _ = self.server.send_cancel_response(
                req,
                CancelGoalResponse {
                    return_code,
                    goals_canceling,
                },
            );
        }
        while let Ok(Some((req, r))) = self.server.receive_result_request() {
            let known = active.is_some_and(|info| info.goal_id == r.goal_id)
                || self
                    .ended
                    .iter()
                    .any(|(info, ..)| info.goal_id == r.goal_id);
            if known {
                self.waiting.push((req, r.goal_id));
            } else {
                let _ = self.server.send_result(
                    req,
                    GetResultResponse {
                        status: GoalStatusEnum::Unknown,
                        result: A::Result::default(),
                    },
                );
            }
        }
        self.answer_waiting();
        cancel
    }

    /// Publishes the status of every goal known: the ended ones and `active`.
    pub fn statuses(&self, active: Option<&GoalInfo>) {
        let mut status_list: Vec<GoalStatus> = self
            .ended
            .iter()
            .map(|(info, status, _)| GoalStatus {
                goal_info: info.clone(),
                status: *status,
            })
            .collect();
        if let Some(info) = active {
            status_list.push(GoalStatus {
                goal_info: info.clone(),
                status: GoalStatusEnum::Executing,
            });
        }
        let _ = self
            .server
            .send_goal_statuses(GoalStatusArray { status_list });
    }
}

/// Whether a cancel request names `goal` (or every goal).
fn cancel_names(request: &impl serde::Serialize, goal: &GoalId) -> bool {
    // The request's fields are private to ros2-client; its serde form is not.
    let Ok(r) = serde_json::to_value(request) else {
        return false;
    };
    let id = &r["goal_info"]["goal_id"];
    serde_json::to_value(goal).is_ok_and(|g| *id == g)
        || serde_json::to_value(GoalId::ZERO).is_ok_and(|z| *id == z)
}
