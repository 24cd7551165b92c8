//! Prints, in hex, the DDS payload that ros2-client sends for a reskill_msgs/WorldState given as
//! JSON on stdin (the field names of the .msg; `stamp` as `{"sec", "nanosec"}`).
//!
//! tests/ros/test_interfaces.py compares it with rclpy's bytes for the same message: one CDR
//! layout on both sides is what lets the Rust nodes and ROS 2 tools understand each other.

use std::io::Read;
use std::process::ExitCode;

use reskill_msgs::reskill_msgs::WorldState;
use ros2_client::dds::rustdds::CDRSerializerAdapter;
use ros2_client::dds::rustdds::no_key::SerializerAdapter;

fn main() -> ExitCode {
    match run() {
        Ok(hex) => {
            println!("{hex}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("cdr: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<String, String> {
    let mut json = String::new();
    std::io::stdin()
        .read_to_string(&mut json)
        .map_err(|e| format!("reading stdin: {e}"))?;
    let message: WorldState =
        serde_json::from_str(&json).map_err(|e| format!("stdin is not a WorldState: {e}"))?;
    // The serializer and encapsulation header (representation, then options 00 00) that
    // RustDDS puts in a DATA submessage.
    type Cdr = CDRSerializerAdapter<WorldState>;
    let body = Cdr::to_bytes(&message).map_err(|e| format!("serializing: {e}"))?;
    let header = Cdr::output_encoding().to_bytes();
    Ok(header
        .iter()
        .chain(&[0, 0])
        .chain(body.iter())
        .map(|b| format!("{b:02x}"))
        .collect())
}
