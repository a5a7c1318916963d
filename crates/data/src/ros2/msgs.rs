//! The ROS 2 message types planguard reads and writes, decoded from and encoded to CDR by hand,
//! with their `ros2msg` definitions (the text rosbag2 stores as an MCAP schema: the type's own
//! fields, then each type it uses after a line of 80 `=` and `MSG: pkg/Name`).

use super::cdr::{CdrReader, CdrWriter};

/// A supported message type, from an MCAP schema name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MsgType {
    /// `sensor_msgs/msg/JointState`.
    JointState,
    /// `nav_msgs/msg/Odometry`.
    Odometry,
    /// `geometry_msgs/msg/WrenchStamped`.
    WrenchStamped,
    /// `tf2_msgs/msg/TFMessage`.
    TfMessage,
    /// `std_msgs/msg/String`.
    String,
}

impl MsgType {
    /// Every supported type.
    pub(crate) const ALL: [MsgType; 5] = [
        MsgType::JointState,
        MsgType::Odometry,
        MsgType::WrenchStamped,
        MsgType::TfMessage,
        MsgType::String,
    ];

    /// The ROS 2 type name.
    pub(crate) fn name(self) -> &'static str {
        match self {
            MsgType::JointState => "sensor_msgs/msg/JointState",
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::WrenchStamped => "geometry_msgs/msg/WrenchStamped",
            MsgType::TfMessage => "tf2_msgs/msg/TFMessage",
            MsgType::String => "std_msgs/msg/String",
        }
    }

    /// The type a schema names (`pkg/msg/Name`, or the older `pkg/Name`).
    pub(crate) fn from_schema_name(name: &str) -> Option<MsgType> {
        let canonical = match name.split('/').collect::<Vec<_>>()[..] {
            [pkg, ty] => format!("{pkg}/msg/{ty}"),
            _ => name.to_string(),
        };
        MsgType::ALL.into_iter().find(|t| t.name() == canonical)
    }

    /// The `ros2msg` schema text written for this type.
    pub(crate) fn definition(self) -> String {
        let (main, deps): (&str, &[(&str, &str)]) = match self {
            MsgType::JointState => (
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort",
                &[HEADER_DEP, TIME_DEP],
            ),
            MsgType::Odometry => (
                "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
                &[
                    HEADER_DEP,
                    TIME_DEP,
                    ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance"),
                    ("geometry_msgs/Pose", "Point position\nQuaternion orientation"),
                    ("geometry_msgs/Point", VEC3),
                    ("geometry_msgs/Quaternion", QUAT),
                    ("geometry_msgs/TwistWithCovariance", "Twist twist\nfloat64[36] covariance"),
                    ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular"),
                    ("geometry_msgs/Vector3", VEC3),
                ],
            ),
            MsgType::WrenchStamped => (
                "std_msgs/Header header\ngeometry_msgs/Wrench wrench",
                &[
                    HEADER_DEP,
                    TIME_DEP,
                    ("geometry_msgs/Wrench", "Vector3 force\nVector3 torque"),
                    ("geometry_msgs/Vector3", VEC3),
                ],
            ),
            MsgType::TfMessage => (
                "geometry_msgs/TransformStamped[] transforms",
                &[
                    (
                        "geometry_msgs/TransformStamped",
                        "std_msgs/Header header\nstring child_frame_id\nTransform transform",
                    ),
                    HEADER_DEP,
                    TIME_DEP,
                    ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation"),
                    ("geometry_msgs/Vector3", VEC3),
                    ("geometry_msgs/Quaternion", QUAT),
                ],
            ),
            MsgType::String => ("string data", &[]),
        };
        let mut text = main.to_string();
        for (name, def) in deps {
            text.push_str(&format!("\n{}\nMSG: {name}\n{def}", "=".repeat(80)));
        }
        text
    }
}

const HEADER_DEP: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id",
);
const TIME_DEP: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec");
const VEC3: &str = "float64 x\nfloat64 y\nfloat64 z";
const QUAT: &str = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w";

/// `std_msgs/Header`: a stamp (nanoseconds since the epoch) and a frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader) -> Result<Header, String> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        Ok(Header {
            stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
            frame_id: r.string("header.frame_id")?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp_ns.div_euclid(1_000_000_000) as i32);
        w.u32(self.stamp_ns.rem_euclid(1_000_000_000) as u32);
        w.string(&self.frame_id);
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl JointState {
    pub(crate) fn decode(bytes: &[u8]) -> Result<JointState, String> {
        let mut r = CdrReader::new(bytes)?;
        Ok(JointState {
            header: Header::read(&mut r)?,
            name: r.string_seq("name")?,
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }
}

/// A position and an orientation quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl Pose {
    fn read(r: &mut CdrReader, what: &str) -> Result<Pose, String> {
        let mut p = Pose::default();
        for v in &mut p.position {
            *v = r.f64(what)?;
        }
        for v in &mut p.orientation {
            *v = r.f64(what)?;
        }
        Ok(p)
    }

    fn write(&self, w: &mut CdrWriter) {
        for &v in self.position.iter().chain(&self.orientation) {
            w.f64(v);
        }
    }

    /// The rotation about z (yaw, radians in (-pi, pi]) of the orientation quaternion.
    pub(crate) fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// A pose at (x, y, z) turned by `yaw` about z.
    pub(crate) fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
        let (s, c) = (yaw / 2.0).sin_cos();
        Pose {
            position: [x, y, z],
            orientation: [0.0, 0.0, s, c],
        }
    }
}

fn read_vec3(r: &mut CdrReader, what: &str) -> Result<[f64; 3], String> {
    Ok([r.f64(what)?, r.f64(what)?, r.f64(what)?])
}

fn write_vec3(w: &mut CdrWriter, v: &[f64; 3]) {
    for &x in v {
        w.f64(x);
    }
}

/// `nav_msgs/msg/Odometry` (covariances read past, written as zeros).
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

impl Odometry {
    pub(crate) fn decode(bytes: &[u8]) -> Result<Odometry, String> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::read(&mut r)?;
        let child_frame_id = r.string("child_frame_id")?;
        let pose = Pose::read(&mut r, "pose.pose")?;
        for _ in 0..36 {
            r.f64("pose.covariance")?;
        }
        let linear = read_vec3(&mut r, "twist.twist.linear")?;
        let angular = read_vec3(&mut r, "twist.twist.angular")?;
        for _ in 0..36 {
            r.f64("twist.covariance")?;
        }
        Ok(Odometry {
            header,
            child_frame_id,
            pose,
            linear,
            angular,
        })
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.string(&self.child_frame_id);
        self.pose.write(&mut w);
        (0..36).for_each(|_| w.f64(0.0));
        write_vec3(&mut w, &self.linear);
        write_vec3(&mut w, &self.angular);
        (0..36).for_each(|_| w.f64(0.0));
        w.finish()
    }
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct WrenchStamped {
    pub header: Header,
    pub force: [f64; 3],
    pub torque: [f64; 3],
}

impl WrenchStamped {
    pub(crate) fn decode(bytes: &[u8]) -> Result<WrenchStamped, String> {
        let mut r = CdrReader::new(bytes)?;
        Ok(WrenchStamped {
            header: Header::read(&mut r)?,
            force: read_vec3(&mut r, "wrench.force")?,
            torque: read_vec3(&mut r, "wrench.torque")?,
        })
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        write_vec3(&mut w, &self.force);
        write_vec3(&mut w, &self.torque);
        w.finish()
    }
}

/// One `geometry_msgs/msg/TransformStamped`: `child` placed in `header.frame_id` (the parent).
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Transform {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: Pose,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct TfMessage {
    pub transforms: Vec<Transform>,
}

impl TfMessage {
    pub(crate) fn decode(bytes: &[u8]) -> Result<TfMessage, String> {
        let mut r = CdrReader::new(bytes)?;
        // A TransformStamped takes at least 4 + 4 + 4 + 4 + 56 bytes.
        let n = r.len(72, "transforms")?;
        let transforms = (0..n)
            .map(|_| {
                Ok(Transform {
                    header: Header::read(&mut r)?,
                    child_frame_id: r.string("child_frame_id")?,
                    pose: Pose::read(&mut r, "transform")?,
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(TfMessage { transforms })
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.u32(self.transforms.len() as u32);
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            t.pose.write(&mut w);
        }
        w.finish()
    }
}

/// `std_msgs/msg/String`.
pub(crate) fn decode_string(bytes: &[u8]) -> Result<String, String> {
    CdrReader::new(bytes)?.string("data")
}

/// `std_msgs/msg/String`.
pub(crate) fn encode_string(s: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(s);
    w.finish()
}

#[cfg(test)]
mod tests {
    //! Checked against single messages encoded by the official Python serializer
    //! (`mcap_ros2._dynamic.serialize_dynamic`, written by scripts/make_mcap_fixture.py).
    use super::*;
    use serde_json::Value;

    fn samples() -> Vec<Value> {
        let text = include_str!("../../tests/fixtures/mcap/cdr_samples.json");
        serde_json::from_str::<Value>(text)
            .unwrap()
            .as_array()
            .unwrap()
            .clone()
    }

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    fn f(v: &Value) -> f64 {
        v.as_f64().unwrap()
    }

    /// serde_json's float parsing may be one ulp off Python's shortest repr; the byte-for-byte
    /// comparisons of the encoders below are exact.
    fn close<const N: usize>(a: [f64; N], b: [f64; N]) {
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() <= 1e-15 * y.abs().max(1.0), "{a:?} vs {b:?}");
        }
    }

    fn floats(v: &Value) -> Vec<f64> {
        v.as_array().unwrap().iter().map(f).collect()
    }

    fn header_of(v: &Value) -> Header {
        Header {
            stamp_ns: v["stamp"]["sec"].as_i64().unwrap() * 1_000_000_000
                + v["stamp"]["nanosec"].as_i64().unwrap(),
            frame_id: v["frame_id"].as_str().unwrap().into(),
        }
    }

    fn sample(ty: MsgType) -> (Vec<u8>, Value) {
        let s = samples()
            .into_iter()
            .find(|s| s["type"] == ty.name())
            .unwrap();
        (hex(s["hex"].as_str().unwrap()), s["msg"].clone())
    }

    #[test]
    fn joint_state_matches_the_official_serializer() {
        let (bytes, m) = sample(MsgType::JointState);
        let js = JointState::decode(&bytes).unwrap();
        assert_eq!(js.header, header_of(&m["header"]));
        let names: Vec<&str> = m["name"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        assert_eq!(js.name, names);
        for (a, b) in [
            (&js.position, "position"),
            (&js.velocity, "velocity"),
            (&js.effort, "effort"),
        ] {
            assert_eq!(a.len(), floats(&m[b]).len());
            a.iter()
                .zip(floats(&m[b]))
                .for_each(|(x, y)| close([*x], [y]));
        }
        assert_eq!(js.encode(), bytes, "our encoder writes the same bytes");
    }

    #[test]
    fn odometry_matches_the_official_serializer() {
        let (bytes, m) = sample(MsgType::Odometry);
        let od = Odometry::decode(&bytes).unwrap();
        assert_eq!(od.header, header_of(&m["header"]));
        assert_eq!(od.child_frame_id, m["child_frame_id"].as_str().unwrap());
        let p = &m["pose"]["pose"];
        close(
            od.pose.position,
            [
                f(&p["position"]["x"]),
                f(&p["position"]["y"]),
                f(&p["position"]["z"]),
            ],
        );
        let q = &p["orientation"];
        close(
            od.pose.orientation,
            [f(&q["x"]), f(&q["y"]), f(&q["z"]), f(&q["w"])],
        );
        let t = &m["twist"]["twist"];
        close(
            [od.linear[0], od.angular[2]],
            [f(&t["linear"]["x"]), f(&t["angular"]["z"])],
        );
        // The fixture's covariances are not zero, so re-encoding differs only there.
        assert_eq!(Odometry::decode(&od.encode()).unwrap(), od);
    }

    #[test]
    fn wrench_tf_and_string_match_the_official_serializer() {
        let (bytes, m) = sample(MsgType::WrenchStamped);
        let w = WrenchStamped::decode(&bytes).unwrap();
        let fo = &m["wrench"]["force"];
        close(w.force, [f(&fo["x"]), f(&fo["y"]), f(&fo["z"])]);
        close([w.torque[2]], [f(&m["wrench"]["torque"]["z"])]);
        assert_eq!(w.encode(), bytes);

        let (bytes, m) = sample(MsgType::TfMessage);
        let tf = TfMessage::decode(&bytes).unwrap();
        let trs = m["transforms"].as_array().unwrap();
        assert_eq!(tf.transforms.len(), trs.len());
        for (t, v) in tf.transforms.iter().zip(trs) {
            assert_eq!(t.header, header_of(&v["header"]));
            assert_eq!(t.child_frame_id, v["child_frame_id"].as_str().unwrap());
            close(
                [t.pose.position[0], t.pose.orientation[3]],
                [
                    f(&v["transform"]["translation"]["x"]),
                    f(&v["transform"]["rotation"]["w"]),
                ],
            );
        }
        assert_eq!(tf.encode(), bytes);

        let (bytes, m) = sample(MsgType::String);
        assert_eq!(decode_string(&bytes).unwrap(), m["data"].as_str().unwrap());
        assert_eq!(encode_string(m["data"].as_str().unwrap()), bytes);
    }

    #[test]
    fn truncated_messages_are_errors_not_panics() {
        let (bytes, _) = sample(MsgType::Odometry);
        for n in [0, 3, 4, 10, bytes.len() - 1] {
            assert!(Odometry::decode(&bytes[..n]).is_err(), "{n} bytes");
        }
        let (bytes, _) = sample(MsgType::TfMessage);
        assert!(TfMessage::decode(&bytes[..bytes.len() - 8]).is_err());
    }

    #[test]
    fn yaw_and_type_names() {
        let p = Pose::planar(1.0, 2.0, 0.0, -3.0);
        assert!((p.yaw() + 3.0).abs() < 1e-12);
        assert_eq!(
            MsgType::from_schema_name("sensor_msgs/JointState"),
            Some(MsgType::JointState)
        );
        assert_eq!(
            MsgType::from_schema_name("tf2_msgs/msg/TFMessage"),
            Some(MsgType::TfMessage)
        );
        assert_eq!(MsgType::from_schema_name("sensor_msgs/msg/Image"), None);
    }
}
