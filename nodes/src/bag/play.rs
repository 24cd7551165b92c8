//! `reskill play`: a rosbag2 MCAP bag published over DDS, in log-time order at `rate` times
//! the recorded pace, each topic with the QoS it was offered with (reliable, or transient local
//! for latched facts), and `/clock` carrying the recorded time. A topic whose type reskill does
//! not know, or whose encoding is not ros2msg/cdr, is skipped with a warning; a bag cut off
//! mid-way (its recorder died) plays up to where it ends, with a warning.

use crate::bag::Qos;
use crate::bag::record::{ForType, profile, with_type};
use crate::ros;
use crate::ros::model_watch::advertise;
use reskill_msgs::RosType;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::rosgraph_msgs::Clock;
use ros2_client::Node;
use ros2_client::dds::rustdds::no_key::DeserializerAdapter;
use ros2_client::dds::rustdds::{CDRDeserializerAdapter, RepresentationIdentifier};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Publishes one message given in CDR (encapsulation header first).
type Play = Box<dyn FnMut(&[u8]) -> Result<(), String>>;

/// A bag's messages, in log-time order.
pub struct Bag {
    /// Channel id -> (topic, type, qos).
    pub topics: BTreeMap<u16, (String, String, Qos)>,
    /// (log time ns, channel, CDR, publish time ns).
    pub messages: Vec<(u64, u16, Vec<u8>, u64)>,
    /// What could not be read, said once.
    pub warnings: Vec<String>,
    /// The bag's own facts: the `custom_data` of its rosbag2 metadata (empty when cut off).
    pub facts: BTreeMap<String, String>,
}

/// The `custom_data` of the `rosbag2` metadata record among `bytes`' records.
fn facts(bytes: &[u8]) -> BTreeMap<String, String> {
    let Ok(records) = mcap::read::LinearReader::new(bytes) else {
        return BTreeMap::new();
    };
    records
        .map_while(Result::ok)
        .find_map(|r| match r {
            mcap::records::Record::Metadata(m) if m.name == "rosbag2" => {
                m.metadata.get("serialized_metadata").cloned()
            }
            _ => None,
        })
        .and_then(|y| serde_yaml_ng::from_str::<serde_yaml_ng::Value>(&y).ok())
        .and_then(|v| {
            let custom = v.get("rosbag2_bagfile_information")?.get("custom_data")?;
            serde_yaml_ng::from_value::<BTreeMap<String, String>>(custom.clone()).ok()
        })
        .unwrap_or_default()
}

/// The QoS a channel's `offered_qos_profiles` says it was offered with.
fn offered(metadata: &BTreeMap<String, String>) -> Qos {
    let latched = metadata
        .get("offered_qos_profiles")
        .and_then(|y| serde_yaml_ng::from_str::<serde_yaml_ng::Value>(y).ok())
        .and_then(|v| v.get(0)?.get("durability")?.as_u64())
        == Some(1);
    if latched { Qos::Latched } else { Qos::Reliable }
}

/// Reads the bag at `path`: a file that is not a rosbag2 MCAP bag is an error; unreadable
/// parts are warnings.
pub fn read(path: &Path) -> anyhow::Result<Bag> {
    let bytes = reskill::input::read(path, reskill::input::BAG)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut header = mcap::read::LinearReader::new(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not an MCAP file ({e})", path.display()))?;
    match header.next() {
        Some(Ok(mcap::records::Record::Header(h))) if h.profile == "ros2" => {}
        Some(Ok(mcap::records::Record::Header(h))) => anyhow::bail!(
            "{}: an MCAP file of profile {:?}, not a rosbag2 bag (profile \"ros2\")",
            path.display(),
            h.profile
        ),
        _ => anyhow::bail!("{}: not an MCAP file (no header record)", path.display()),
    }
    let mut bag = Bag {
        topics: BTreeMap::new(),
        messages: Vec::new(),
        warnings: Vec::new(),
        facts: facts(&bytes),
    };
    let stream =
        mcap::MessageStream::new(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                bag.warnings.push(format!(
                    "the bag ends in an unreadable record after {} messages ({e}): playing what precedes it",
                    bag.messages.len()
                ));
                break;
            }
        };
        let c = &m.channel;
        if !bag.topics.contains_key(&c.id) {
            let ty = c
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.encoding.clone()));
            match ty {
                Some((ty, enc)) if enc == "ros2msg" && c.message_encoding == "cdr" => {
                    bag.topics
                        .insert(c.id, (c.topic.clone(), ty, offered(&c.metadata)));
                }
                other => {
                    bag.warnings.push(format!(
                        "{}: schema {other:?} with message encoding {:?} is not ros2msg/cdr: skipped",
                        c.topic, c.message_encoding
                    ));
                    bag.topics
                        .insert(c.id, (c.topic.clone(), String::new(), Qos::Reliable));
                }
            }
        }
        if !bag.topics[&c.id].1.is_empty() {
            bag.messages
                .push((m.log_time, c.id, m.data.into_owned(), m.publish_time));
        }
    }
    bag.messages.sort_by_key(|(t, c, ..)| (*t, *c));
    Ok(bag)
}

/// A message of type `M` from its CDR (encapsulation header first).
pub fn decode<M: DeserializeOwned>(cdr: &[u8]) -> Result<M, String> {
    let (Some(rep), Some(body)) = (cdr.get(..2), cdr.get(4..)) else {
        return Err(format!("a message of {} bytes", cdr.len()));
    };
    let rep = RepresentationIdentifier::from_bytes(rep).map_err(|e| e.to_string())?;
    CDRDeserializerAdapter::<M>::from_bytes(body, rep).map_err(|e| e.to_string())
}

/// A publisher of a topic taking CDR.
struct Player<'a> {
    node: &'a mut Node,
    topic: &'a str,
    qos: Qos,
}

impl ForType for Player<'_> {
    type Out = anyhow::Result<Play>;

    fn run<M: Serialize + DeserializeOwned + RosType + 'static>(self) -> Self::Out {
        let publisher = advertise::<M>(self.node, self.topic, M::type_name(), profile(self.qos))?;
        let topic = self.topic.to_string();
        Ok(Box::new(move |cdr: &[u8]| {
            let m = decode::<M>(cdr).map_err(|e| format!("{topic}: not a {}: {e}", M::NAME))?;
            publisher.publish(m).map_err(|e| format!("{topic}: {e}"))
        }))
    }
}

/// Plays `bag` at `rate` times its pace (once, or until `stop` with `repeat`) after `delay`, in
/// which subscribers match the new publishers; the messages published.
pub fn play(
    bag: &Bag,
    rate: f64,
    repeat: bool,
    delay: Duration,
    stop: &AtomicBool,
) -> anyhow::Result<u64> {
    let context = ros::context()?;
    let mut node = ros::node(&context, "reskill_play", &Default::default(), |_, _| Ok(()))?;
    ros::spin(&mut node)?;
    let clock = advertise::<Clock>(&mut node, "/clock", Clock::type_name(), ros::reliable(100))?;
    let mut players: BTreeMap<u16, Play> = BTreeMap::new();
    for (id, (topic, ty, qos)) in &bag.topics {
        if ty.is_empty() || topic == "/clock" {
            continue;
        }
        let p = Player {
            node: &mut node,
            topic,
            qos: *qos,
        };
        match with_type(ty, p) {
            Some(p) => {
                players.insert(*id, p?);
            }
            None => eprintln!("reskill play: {topic}: reskill does not know type {ty}: skipped"),
        }
    }
    // Subscribers need a moment to match before the first message goes out.
    std::thread::sleep(delay);
    let mut published = 0u64;
    let Some(&(first, ..)) = bag.messages.first() else {
        return Ok(0);
    };
    loop {
        let started = Instant::now();
        for (t, channel, cdr, _) in &bag.messages {
            if stop.load(Ordering::Relaxed) {
                return Ok(published);
            }
            let due = Duration::from_secs_f64((t - first) as f64 * 1e-9 / rate);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
            let Some(p) = players.get_mut(channel) else {
                continue;
            };
            let _ = clock.publish(Clock {
                clock: Time::from_nanos(*t as i64),
            });
            match p(cdr) {
                Ok(()) => published += 1,
                Err(why) => eprintln!("reskill play: {why}"),
            }
        }
        if !repeat {
            // ros2-client cannot wait for acknowledgements: give the reliable writers time to
            // deliver the last messages before the process ends.
            std::thread::sleep(Duration::from_secs(1));
            return Ok(published);
        }
    }
}
