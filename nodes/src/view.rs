//! `reskill view`: what a viewer draws, for a browser with no ROS. The topics of the Foxglove
//! layout (`config/view/foxglove-layout.json`: the robot model, the frames, the markers, the
//! judgements it plots) are taken over DDS as `reskill record` takes them and served on a
//! Foxglove WebSocket (the Foxglove SDK): each topic one channel in CDR with the type's full
//! `ros2msg` definition, as a bag holds it, so the Foxglove app connected to `ws://HOST:PORT`
//! decodes them as it decodes a bag. A WebSocket has no latching: what a latched topic last sent
//! goes out again every second, so a browser that connects late still gets the robot and its
//! fixed frames.

use crate::bag::record::Recorder;
use crate::bag::{self, record};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What the view serves.
pub const TOPICS: [&str; 15] = [
    "/robot_description",
    "/joint_states",
    "/tf",
    "/tf_static",
    "/reskill/markers/door",
    "/reskill/markers/belief",
    "/reskill/markers/preconditions",
    "/reskill/markers/failure_mode",
    "/reskill/markers/waypoints",
    "/reskill/belief",
    "/reskill/symbolic_state",
    "/reskill/failure_mode",
    "/reskill/skill_events",
    "/reskill/sim/world_state",
    "/clock",
];

/// How often what latched topics last sent goes out again.
const RESEND: Duration = Duration::from_secs(1);

/// Serves the view on `host`:`port` (0: any free port) until `stop` is set; `ready` is told the
/// port once the server listens.
pub fn serve(
    host: &str,
    port: u16,
    stop: &AtomicBool,
    ready: impl FnOnce(u16),
) -> anyhow::Result<()> {
    let wanted: Vec<String> = TOPICS.iter().map(|t| t.to_string()).collect();
    let topics = record::select(&wanted)?;
    let context = foxglove::Context::new();
    let mut channels = Vec::new();
    for &(topic, ty, _) in &topics {
        let definition = bag::full_definition(ty)?;
        let schema = foxglove::Schema::new(ty, "ros2msg", definition.into_bytes());
        channels.push(
            foxglove::ChannelBuilder::new(topic)
                .context(&context)
                .message_encoding("cdr")
                .schema(schema)
                .build_raw()
                .map_err(|e| anyhow::anyhow!("channel {topic}: {e}"))?,
        );
    }
    let server = foxglove::WebSocketServer::new()
        .name("reskill")
        .bind(host, port)
        .context(&context)
        .start_blocking()
        .map_err(|e| anyhow::anyhow!("the WebSocket server on {host}:{port}: {e}"))?;
    let mut recorder = Recorder::new("reskill_view", &topics)?;
    ready(server.port());
    let mut resent = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let any = recorder.take(|i, cdr, _, _| {
            channels[i].log(cdr);
            Ok(())
        })?;
        if resent.elapsed() >= RESEND {
            for (i, cdr) in recorder.latched() {
                channels[i].log(cdr);
            }
            resent = Instant::now();
        }
        if !any {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    server.stop().wait_blocking();
    Ok(())
}
