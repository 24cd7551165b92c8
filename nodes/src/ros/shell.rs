//! The shell of the nodes that judge and act with a model (the precondition monitor, the
//! failure classifier and the skill executor): the ROS node with its parameters read at start,
//! the model it follows on `/reskill/model`, and its log on rosout.

use crate::ros;
use crate::ros::model_watch::{self, ModelWatch};
use crate::ros::params::{Get, Values};
use reskill_msgs::builtin_interfaces::Time;
use ros2_client::ros2::LogLevel;
use ros2_client::{Context, Node};

pub struct Shell {
    pub node: Node,
    pub model: ModelWatch,
    /// The DDS context, whose discovery tells what others publish (and as which type).
    pub context: Context,
}

impl Shell {
    /// The node `name` with `values` as its parameters, starting with the model of its `model`
    /// parameter and following the announcements on its `model_topic`.
    pub fn new(name: &str, values: &Values) -> anyhow::Result<Self> {
        let context = ros::context()?;
        let mut node = ros::node(&context, name, values, model_watch::read_at_start)?;
        let model = ModelWatch::new(
            &mut node,
            &values.string("model_topic"),
            &values.string("model"),
        )?;
        Ok(Shell {
            node,
            model,
            context,
        })
    }

    /// Says on rosout what the node does (`doing` "with the model ..."), or `without` when it
    /// has no model yet.
    pub fn say_model(&self, doing: &str, without: &str) {
        let msg = match self.model.current() {
            Some(m) => format!("{doing} with the model {}", model_watch::describe(&m.info)),
            None => without.to_string(),
        };
        self.log(LogLevel::Info, &msg);
    }

    /// Loads the model announced since the last call, if any (and says so).
    pub fn follow_model(&mut self) {
        self.model.poll(&self.node);
    }

    pub fn log(&self, level: LogLevel, msg: &str) {
        ros::log(&self.node, Time::now(), level, msg);
    }
}
