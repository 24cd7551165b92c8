//! The markers a viewer (RViz, Foxglove) draws beside the frames ([`crate::frames`]), one
//! `visualization_msgs/MarkerArray` topic per node: the door's solids (the sim), the believed
//! handle with its covariance ellipsoid (the estimator), each precondition's probability beside
//! the hand (the monitor), the failure mode (the classifier) and the path through the waypoints
//! of the skill being run (the executor). Every marker is drawn in a frame of the TF tree.

use crate::frames::{DOOR_HANDLE, DOOR_PANEL, Throttle};
use crate::ros;
use crate::ros::model_watch::advertise;
use crate::ros::params::{self, Declared, Get, Values};
use nalgebra::{Isometry3, Matrix3, Rotation3, SymmetricEigen, UnitQuaternion};
use reskill::robot::sim::{Solid, SolidShape};
use reskill::robot::world;
use reskill_msgs::RosType;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::geometry_msgs::{Point, Pose, Vector3};
use reskill_msgs::reskill_msgs::{Belief, FailureMode, SymbolicState};
use reskill_msgs::std_msgs::{ColorRGBA, Header};
use reskill_msgs::visualization_msgs::{Marker, MarkerArray};
use ros2_client::{Node, ParameterValue, Publisher};

/// The belief's ellipsoid spans this many standard deviations either side of the handle.
pub const SIGMAS: f64 = 2.0;

/// Text height (m) and the spacing of the lines near the hand.
const TEXT: f64 = 0.03;
const LINE: f64 = 0.04;
/// How far above the hand the first line stands (m).
const TEXT_HEIGHT: f64 = 0.35;

const DOOR_WOOD: ColorRGBA = rgba(0.55, 0.42, 0.3, 1.0);
const METAL: ColorRGBA = rgba(0.75, 0.75, 0.78, 1.0);
const BELIEF: ColorRGBA = rgba(0.1, 0.5, 1.0, 0.4);
const HOLDS: ColorRGBA = rgba(0.2, 0.85, 0.3, 1.0);
const FAILS: ColorRGBA = rgba(0.95, 0.25, 0.2, 1.0);
const PLAIN: ColorRGBA = rgba(0.9, 0.9, 0.9, 1.0);
const PATH: ColorRGBA = rgba(1.0, 0.75, 0.1, 1.0);

/// A node's marker topic and how often it is drawn: the parameters `markers_topic` and
/// `view_rate` (per second of the stamps).
pub struct Markers {
    publisher: Publisher<MarkerArray>,
    pace: Throttle,
}

impl Markers {
    /// The parameters, with the topic's default.
    pub fn declared(topic: &str) -> [Declared; 2] {
        [
            params::ros_name("markers_topic", topic),
            Declared {
                name: "view_rate",
                default: ParameterValue::Double(30.0),
                check: params::non_negative,
            },
        ]
    }

    pub fn new(node: &mut Node, values: &Values) -> anyhow::Result<Self> {
        Ok(Markers {
            publisher: advertise(
                node,
                &values.string("markers_topic"),
                MarkerArray::type_name(),
                ros::reliable(10),
            )?,
            pace: Throttle::new(values.double("view_rate")),
        })
    }

    /// Whether a view stamped `stamp` is due.
    pub fn due(&mut self, stamp: Time) -> bool {
        self.pace.due(stamp.to_nanos())
    }

    pub fn publish(&self, m: MarkerArray) {
        let _ = self.publisher.publish(m);
    }
}

const fn rgba(r: f32, g: f32, b: f32, a: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a }
}

fn pose(p: &Isometry3<f64>) -> Pose {
    crate::ros::pose::to_pose(p)
}

fn point(v: &nalgebra::Vector3<f64>) -> Point {
    Point {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn marker(frame: &str, stamp: Time, ns: &str, id: i32, kind: i32) -> Marker {
    Marker {
        header: Header {
            stamp,
            frame_id: frame.to_string(),
        },
        ns: ns.to_string(),
        id,
        kind,
        action: Marker::ADD,
        pose: Pose::default(),
        scale: Vector3 {
            x: 1.0,
            y: 1.0,
            z: 1.0,
        },
        ..Marker::default()
    }
}

/// Line `line` of the text above the hand: the judged state's TCP, in the state's frame.
fn text(header: &Header, state: &[f64; world::DIM], ns: &str, line: usize, s: String) -> Marker {
    let mut m = marker(
        &header.frame_id,
        header.stamp,
        ns,
        line as i32,
        Marker::TEXT_VIEW_FACING,
    );
    let t = world::TCP;
    m.pose.position = Point {
        x: state[t],
        y: state[t + 1],
        z: state[t + 2] + TEXT_HEIGHT - LINE * line as f64,
    };
    m.scale.z = TEXT;
    m.text = s;
    m
}

/// The door panel's and the handle's solids in their moving frames (`door_panel`,
/// `door_handle`).
pub fn door(stamp: Time, panel: &[Solid], handle: &[Solid]) -> MarkerArray {
    let mut markers = Vec::new();
    for (frame, solids, color) in [(DOOR_PANEL, panel, DOOR_WOOD), (DOOR_HANDLE, handle, METAL)] {
        for s in solids {
            let id = markers.len() as i32;
            let (kind, scale, rotate) = match s.shape {
                SolidShape::Box(e) => (Marker::CUBE, e, None),
                SolidShape::Ball(r) => (Marker::SPHERE, [2.0 * r; 3], None),
                // A marker's cylinder stands on its z axis; the solid's stands on y.
                SolidShape::Cylinder { length, radius } => (
                    Marker::CYLINDER,
                    [2.0 * radius, 2.0 * radius, length],
                    Some(UnitQuaternion::from_axis_angle(
                        &nalgebra::Vector3::x_axis(),
                        -std::f64::consts::FRAC_PI_2,
                    )),
                ),
            };
            let mut m = marker(frame, stamp, "door", id, kind);
            // The door's frames move: its solids follow them, as TF has them when drawn.
            m.frame_locked = true;
            let mut p = s.pose;
            if let Some(r) = rotate {
                p.rotation *= r;
            }
            m.pose = pose(&p);
            m.scale = Vector3 {
                x: scale[0],
                y: scale[1],
                z: scale[2],
            };
            m.color = color;
            markers.push(m);
        }
    }
    MarkerArray { markers }
}

/// The axes and half-widths (m) of the belief's [`SIGMAS`] ellipsoid about the handle: the
/// covariance's eigenvectors as a rotation and `SIGMAS` standard deviations along each.
pub fn ellipsoid(covariance: &[f64; 9]) -> (UnitQuaternion<f64>, [f64; 3]) {
    let c = Matrix3::from_row_slice(covariance);
    let eigen = SymmetricEigen::new((c + c.transpose()) * 0.5);
    let mut axes = eigen.eigenvectors;
    // A rotation has determinant +1: flip an axis of a reflection.
    if axes.determinant() < 0.0 {
        axes.column_mut(2).neg_mut();
    }
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let half = eigen.eigenvalues.map(|v| SIGMAS * v.max(0.0).sqrt());
    (r, [half[0], half[1], half[2]])
}

/// The believed handle, in the belief's frame: its [`SIGMAS`] ellipsoid (at least a millimetre
/// across, so a certain belief still shows) and a line saying what it rests on.
pub fn belief(b: &Belief) -> MarkerArray {
    let frame = &b.header.frame_id;
    let stamp = b.header.stamp;
    let h = world::HANDLE;
    let at = nalgebra::Vector3::new(b.state[h], b.state[h + 1], b.state[h + 2]);
    let (rotation, half) = ellipsoid(&b.handle_covariance);
    let mut e = marker(frame, stamp, "belief", 0, Marker::SPHERE);
    e.pose = pose(&Isometry3::from_parts(at.into(), rotation));
    e.scale = Vector3 {
        x: (2.0 * half[0]).max(1e-3),
        y: (2.0 * half[1]).max(1e-3),
        z: (2.0 * half[2]).max(1e-3),
    };
    e.color = BELIEF;
    let mut t = marker(frame, stamp, "belief", 1, Marker::TEXT_VIEW_FACING);
    t.pose.position = point(&(at + nalgebra::Vector3::new(0.0, 0.0, 0.08)));
    t.scale.z = TEXT;
    t.color = BELIEF;
    t.color.a = 1.0;
    let sd = |i: usize| 1e3 * b.handle_covariance[4 * i].max(0.0).sqrt();
    t.text = format!(
        "handle: {} observations, sd {:.1} {:.1} {:.1} mm",
        b.observations,
        sd(0),
        sd(1),
        sd(2)
    );
    MarkerArray {
        markers: vec![e, t],
    }
}

/// Each precondition's probability as a line of text above the hand, green where it holds;
/// below them, whether the state is a failure or the goal.
pub fn preconditions(s: &SymbolicState) -> MarkerArray {
    let mut markers: Vec<Marker> = s
        .names
        .iter()
        .zip(&s.probability)
        .zip(&s.holds)
        .enumerate()
        .map(|(i, ((name, p), &holds))| {
            let mut m = text(
                &s.header,
                &s.state,
                "preconditions",
                i,
                format!("{name}: {p:.2}"),
            );
            m.color = if holds { HOLDS } else { PLAIN };
            m
        })
        .collect();
    let (verdict, color) = match (s.failure, s.goal) {
        (true, _) => ("failure: no precondition holds", FAILS),
        (_, true) => ("goal", HOLDS),
        _ => ("", PLAIN),
    };
    let mut m = text(
        &s.header,
        &s.state,
        "preconditions",
        s.names.len(),
        verdict.to_string(),
    );
    m.color = color;
    markers.push(m);
    MarkerArray { markers }
}

/// The failure mode of `f` as a line above the hand, under the monitor's `lines` lines.
pub fn failure_mode(f: &FailureMode, lines: usize) -> MarkerArray {
    let p = usize::try_from(f.mode)
        .ok()
        .and_then(|m| f.posterior.get(m))
        .copied()
        .unwrap_or(0.0);
    let mut m = text(
        &f.header,
        &f.state,
        "failure_mode",
        lines,
        format!("failure mode {} (p = {p:.2})", f.mode),
    );
    m.id = 0;
    m.color = FAILS;
    MarkerArray { markers: vec![m] }
}

/// Takes the failure mode's line away (the state stamped `header` is no failure).
pub fn no_failure_mode(header: &Header) -> MarkerArray {
    let mut m = marker(
        &header.frame_id,
        header.stamp,
        "failure_mode",
        0,
        Marker::TEXT_VIEW_FACING,
    );
    m.action = Marker::DELETE;
    MarkerArray { markers: vec![m] }
}

/// The skill `name` about to run, in `frame` (the arm's base): the path its targets take, a
/// sphere at each waypoint and its name at the last.
pub fn waypoints(
    name: &str,
    frame: &str,
    stamp: Time,
    path: &[Isometry3<f64>],
    waypoints: &[Isometry3<f64>],
) -> MarkerArray {
    let mut line = marker(frame, stamp, "waypoints", 0, Marker::LINE_STRIP);
    line.scale = Vector3 {
        x: 0.004,
        ..Vector3::default()
    };
    line.color = PATH;
    line.points = path.iter().map(|p| point(&p.translation.vector)).collect();
    let mut spheres = marker(frame, stamp, "waypoints", 1, Marker::SPHERE_LIST);
    spheres.scale = Vector3 {
        x: 0.015,
        y: 0.015,
        z: 0.015,
    };
    spheres.color = PATH;
    spheres.points = waypoints
        .iter()
        .map(|p| point(&p.translation.vector))
        .collect();
    let mut label = marker(frame, stamp, "waypoints", 2, Marker::TEXT_VIEW_FACING);
    if let Some(last) = waypoints.last().or(path.last()) {
        label.pose.position = point(&(last.translation.vector + nalgebra::Vector3::z() * 0.05));
    }
    label.scale.z = TEXT;
    label.color = PATH;
    label.text = name.to_string();
    MarkerArray {
        markers: vec![line, spheres, label],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ellipsoid_has_the_covariance_axes_and_two_sigma_half_widths() {
        // sd 3 cm along (1, 1, 0)/sqrt 2, 1 cm along (1, -1, 0)/sqrt 2 and 2 cm along z.
        let (a, b, c) = (0.03f64.powi(2), 0.01f64.powi(2), 0.02f64.powi(2));
        let cov = [
            (a + b) / 2.0,
            (a - b) / 2.0,
            0.0,
            (a - b) / 2.0,
            (a + b) / 2.0,
            0.0,
            0.0,
            0.0,
            c,
        ];
        let (r, half) = ellipsoid(&cov);
        let mut found: Vec<(f64, nalgebra::Vector3<f64>)> = (0..3)
            .map(|k| {
                let mut axis = nalgebra::Vector3::zeros();
                axis[k] = 1.0;
                (half[k], r * axis)
            })
            .collect();
        found.sort_by(|x, y| x.0.total_cmp(&y.0));
        let diag = nalgebra::Vector3::new(1.0, -1.0, 0.0).normalize();
        let want = [
            (0.02, diag),
            (0.04, nalgebra::Vector3::z()),
            (0.06, nalgebra::Vector3::new(1.0, 1.0, 0.0).normalize()),
        ];
        for ((h, axis), (wh, waxis)) in found.iter().zip(want) {
            assert!((h - wh).abs() < 1e-9, "half-width {h} for {wh}");
            assert!(
                axis.dot(&waxis).abs() > 1.0 - 1e-9,
                "{axis:?} for {waxis:?}"
            );
        }
        assert!(
            (r.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-9,
            "a proper rotation"
        );
    }

    #[test]
    fn the_preconditions_read_as_judged_and_a_failure_says_so() {
        let mut state = [0.0; world::DIM];
        state[world::TCP + 2] = 0.5;
        let s = SymbolicState {
            header: Header {
                stamp: Time::ZERO,
                frame_id: "panda_link0".into(),
            },
            state,
            names: vec!["reach".into(), "rotate".into(), "goal".into()],
            probability: vec![0.91, 0.2, 0.0],
            holds: vec![true, false, false],
            failure: false,
            ..SymbolicState::default()
        };
        let m = preconditions(&s).markers;
        let texts: Vec<_> = m.iter().map(|m| m.text.as_str()).collect();
        assert_eq!(texts, ["reach: 0.91", "rotate: 0.20", "goal: 0.00", ""]);
        assert_eq!(m[0].color, HOLDS);
        assert_eq!(m[1].color, PLAIN);
        assert!(m.iter().all(|m| m.header.frame_id == "panda_link0"));
        // Line by line above the hand, first on top.
        let z: Vec<f64> = m.iter().map(|m| m.pose.position.z).collect();
        assert!(z.windows(2).all(|w| w[0] > w[1]) && z[3] > 0.5, "{z:?}");
        let failed = SymbolicState {
            holds: vec![false; 3],
            failure: true,
            ..s
        };
        let m = preconditions(&failed).markers;
        assert_eq!(m[3].text, "failure: no precondition holds");
        assert_eq!(m[3].color, FAILS);
    }

    #[test]
    fn the_failure_mode_names_the_mode_and_its_posterior() {
        let f = FailureMode {
            mode: 2,
            posterior: vec![0.1, 0.05, 0.85],
            ..FailureMode::default()
        };
        let m = failure_mode(&f, 4).markers;
        assert_eq!(m[0].text, "failure mode 2 (p = 0.85)");
        let gone = no_failure_mode(&f.header).markers;
        assert_eq!((gone[0].ns.as_str(), gone[0].id), ("failure_mode", 0));
        assert_eq!(gone[0].action, Marker::DELETE);
    }

    /// The topics a view file names: its `"/..."` strings (Foxglove) and `Value: /...` lines
    /// (RViz), each up to its message path's field.
    fn named_topics(text: &str) -> Vec<String> {
        let mut topics = Vec::new();
        for piece in text.split('"').chain(text.lines().filter_map(|l| {
            l.trim()
                .strip_prefix("Value: ")
                .filter(|v| v.starts_with('/'))
        })) {
            if piece.starts_with('/') && piece.len() > 1 && !piece.contains(' ') {
                topics.push(piece.split('.').next().unwrap_or(piece).to_string());
            }
        }
        topics
    }

    #[test]
    fn the_view_files_name_only_topics_the_set_publishes_and_bags_hold() {
        let recorded: Vec<&str> = crate::bag::record::TOPICS.iter().map(|t| t.0).collect();
        // The Foxglove 3D panel's publish tools name topics of their own, which reskill does not
        // use.
        let tools = ["/move_base_simple/goal", "/clicked_point", "/initialpose"];
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/view");
        // The Foxglove layout's topics are served by `reskill view` too.
        for (file, served) in [
            ("foxglove-layout.json", &crate::view::TOPICS[..]),
            ("reskill.rviz", &recorded[..]),
        ] {
            let text = std::fs::read_to_string(dir.join(file)).unwrap();
            let topics = named_topics(&text);
            assert!(topics.len() >= 6, "{file}: {topics:?}");
            for t in &topics {
                assert!(
                    (served.contains(&t.as_str()) && recorded.contains(&t.as_str()))
                        || tools.contains(&t.as_str()),
                    "{file} names {t}, which reskill does not serve and record"
                );
            }
            for t in [
                "/robot_description",
                "/reskill/markers/door",
                "/reskill/markers/belief",
            ] {
                assert!(topics.iter().any(|n| n == t), "{file} does not show {t}");
            }
        }
        // The hinge angle's plot indexes the state where the hinge angle is.
        let layout = std::fs::read_to_string(dir.join("foxglove-layout.json")).unwrap();
        for topic in ["/reskill/belief", "/reskill/sim/world_state"] {
            let path = format!("\"{topic}.state[{}]\"", world::HINGE_ANGLE);
            assert!(layout.contains(&path), "the layout plots no {path}");
        }
    }
}
