//! The converter on hand-built ROS 1 payloads: its CDR must be what the
//! recorder's own encoders write for the same values, and decode with the
//! recorder's decoders.

#![expect(
    clippy::float_cmp,
    reason = "the values are copied through, never computed: they must come back exact"
)]

use selfsense_recorder::ros2msg::{
    CameraInfo, CdrReader, Header, Image, JointState, RegionOfInterest, RosMessage, Time,
};

use super::Ros1ToCdr;

const SEP: &str =
    "================================================================================";

/// `std_msgs/Header` as ROS 1 Noetic's definition gives it (comments cut short).
fn header_section() -> String {
    format!(
        "{SEP}\nMSG: std_msgs/Header\n# Standard metadata for higher-level stamped data types.\n\
         # sequence ID: consecutively increasing ID \nuint32 seq\n#Two-integer timestamp\n\
         time stamp\n#Frame this data is associated with\nstring frame_id\n"
    )
}

fn joint_state_definition() -> String {
    format!(
        "# This is a message that holds data to describe the state of a set of torque controlled joints.\n\
         Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n{}",
        header_section()
    )
}

fn image_definition() -> String {
    format!(
        "# This message contains an uncompressed image\n\
         Header header        # Header timestamp should be acquisition time of image\n\
         uint32 height         # image height, that is, number of rows\n\
         uint32 width          # image width, that is, number of columns\n\
         string encoding       # Encoding of pixels -- channel meaning, ordering, size\n\
         uint8 is_bigendian    # is this data bigendian?\n\
         uint32 step           # Full row length in bytes\n\
         uint8[] data          # actual matrix data, size is (step * rows)\n{}",
        header_section()
    )
}

fn camera_info_definition() -> String {
    format!(
        "Header header\nuint32 height\nuint32 width\n\
         # The distortion model used. Supported models are listed in\n\
         string distortion_model\nfloat64[] D\nfloat64[9]  K # 3x3 row-major matrix\n\
         float64[9]  R\nfloat64[12] P # 3x4 row-major matrix\nuint32 binning_x\nuint32 binning_y\n\
         RegionOfInterest roi\n{}{SEP}\nMSG: sensor_msgs/RegionOfInterest\n\
         uint32 x_offset  # Leftmost pixel of the ROI\nuint32 y_offset\nuint32 height\nuint32 width\n\
         bool do_rectify\n",
        header_section()
    )
}

fn tf_definition() -> String {
    format!(
        "geometry_msgs/TransformStamped[] transforms\n{SEP}\nMSG: geometry_msgs/TransformStamped\n\
         Header header\nstring child_frame_id # the frame id of the child frame\nTransform transform\n{}\
         {SEP}\nMSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n\
         {SEP}\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n\
         {SEP}\nMSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
        header_section()
    )
}

/// A ROS 1 serialiser for the tests: little-endian, unaligned.
#[derive(Default)]
struct Ros1 {
    buf: Vec<u8>,
}

impl Ros1 {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend(v.to_le_bytes());
        self
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.buf.extend(v.to_le_bytes());
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend(v.to_le_bytes());
        self
    }
    fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.buf.extend(s.as_bytes());
        self
    }
    fn strings(&mut self, v: &[&str]) -> &mut Self {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
        self
    }
    fn f64s(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
        self
    }
    fn header(&mut self, seq: u32, sec: u32, nsec: u32, frame: &str) -> &mut Self {
        self.u32(seq).u32(sec).u32(nsec).string(frame)
    }
    fn bytes(&self) -> Vec<u8> {
        self.buf.clone()
    }
}

fn joint_state_payload() -> (Vec<u8>, JointState) {
    let names = ["head_pan", "left_s0", "left_s1"];
    let position = [0.25, -1.5, 3.0e-7];
    let velocity = [0.0, 0.125, -2.0];
    let effort = [];
    let ros1 = Ros1::default()
        .header(41, 1_700_000_000, 123_456_789, "base")
        .strings(&names)
        .f64s(&position)
        .f64s(&velocity)
        .f64s(&effort)
        .bytes();
    let expected = JointState {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789,
            },
            frame_id: "base".into(),
        },
        name: names.iter().map(|s| (*s).to_owned()).collect(),
        position: position.to_vec(),
        velocity: velocity.to_vec(),
        effort: effort.to_vec(),
    };
    (ros1, expected)
}

#[test]
fn joint_state_matches_the_recorders_encoding() {
    let (ros1, expected) = joint_state_payload();
    let converter = Ros1ToCdr::new("sensor_msgs/JointState", &joint_state_definition()).unwrap();
    assert_eq!(converter.ros2_type_name(), JointState::TYPE_NAME);
    let cdr = converter.convert(&ros1).unwrap();
    assert_eq!(JointState::from_cdr(&cdr).unwrap(), expected);
    assert_eq!(cdr, expected.to_cdr());
}

#[test]
fn joint_state_schema_is_the_ros2_one() {
    let converter = Ros1ToCdr::new("sensor_msgs/JointState", &joint_state_definition()).unwrap();
    assert_eq!(
        converter.ros2_schema(),
        format!(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
             {SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
             {SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        )
    );
}

#[test]
fn image_matches_the_recorders_encoding() {
    let (width, height) = (5u32, 3u32);
    let data: Vec<u8> = (0..width * height * 3)
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let mut ros1 = Ros1::default();
    ros1.header(7, 12, 999_999_999, "zed_left_camera_optical_frame")
        .u32(height)
        .u32(width)
        .string("bgr8")
        .u8(0)
        .u32(width * 3)
        .u32(data.len() as u32);
    ros1.buf.extend(&data);
    let expected = Image {
        header: Header {
            stamp: Time {
                sec: 12,
                nanosec: 999_999_999,
            },
            frame_id: "zed_left_camera_optical_frame".into(),
        },
        height,
        width,
        encoding: "bgr8".into(),
        is_bigendian: 0,
        step: width * 3,
        data,
    };
    // `sensor_msgs/msg/Image` names the type as well as `sensor_msgs/Image`.
    let converter = Ros1ToCdr::new("sensor_msgs/msg/Image", &image_definition()).unwrap();
    let cdr = converter.convert(&ros1.bytes()).unwrap();
    assert_eq!(Image::from_cdr(&cdr).unwrap(), expected);
    assert_eq!(cdr, expected.to_cdr());
}

#[test]
fn camera_info_fields_d_k_r_p_convert_and_take_ros2_names() {
    let d = [-0.17, 0.027, 0.0004, -0.0002, 0.0];
    let k = [700.0, 0.0, 640.0, 0.0, 701.0, 360.0, 0.0, 0.0, 1.0];
    let r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let p = [
        700.0, 0.0, 640.0, 0.0, 0.0, 701.0, 360.0, 0.0, 0.0, 0.0, 1.0, 0.0,
    ];
    let mut ros1 = Ros1::default();
    ros1.header(3, 100, 5, "head_camera")
        .u32(720)
        .u32(1280)
        .string("plumb_bob")
        .f64s(&d);
    for x in k.iter().chain(&r).chain(&p) {
        ros1.f64(*x);
    }
    ros1.u32(1).u32(2).u32(10).u32(20).u32(30).u32(40).u8(1);
    let expected = CameraInfo {
        header: Header {
            stamp: Time {
                sec: 100,
                nanosec: 5,
            },
            frame_id: "head_camera".into(),
        },
        height: 720,
        width: 1280,
        distortion_model: "plumb_bob".into(),
        d: d.to_vec(),
        k,
        r,
        p,
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest {
            x_offset: 10,
            y_offset: 20,
            height: 30,
            width: 40,
            do_rectify: true,
        },
    };
    let converter = Ros1ToCdr::new("sensor_msgs/CameraInfo", &camera_info_definition()).unwrap();
    let cdr = converter.convert(&ros1.bytes()).unwrap();
    assert_eq!(CameraInfo::from_cdr(&cdr).unwrap(), expected);
    assert_eq!(cdr, expected.to_cdr());
    let schema = converter.ros2_schema();
    assert!(schema.starts_with(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\n"
    ));
    assert!(schema.contains(&format!(
        "{SEP}\nMSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\n"
    )));
}

#[test]
fn tf_message_nested_arrays_convert() {
    let transforms = [
        ("base", "head", [0.06, 0.0, 0.69], [0.0, 0.0, 0.1, 0.995]),
        ("head", "screen", [0.12, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
    ];
    let mut ros1 = Ros1::default();
    ros1.u32(transforms.len() as u32);
    for (i, (parent, child, t, q)) in transforms.iter().enumerate() {
        ros1.header(i as u32, 50, 7 + i as u32, parent)
            .string(child);
        for x in t.iter().chain(q) {
            ros1.f64(*x);
        }
    }
    let converter = Ros1ToCdr::new("tf2_msgs/TFMessage", &tf_definition()).unwrap();
    assert_eq!(converter.ros2_type_name(), "tf2_msgs/msg/TFMessage");
    let cdr = converter.convert(&ros1.bytes()).unwrap();

    let mut r = CdrReader::new(&cdr).unwrap();
    assert_eq!(r.u32().unwrap(), 2);
    for (i, (parent, child, t, q)) in transforms.iter().enumerate() {
        assert_eq!(r.i32().unwrap(), 50);
        assert_eq!(r.u32().unwrap(), 7 + i as u32);
        assert_eq!(r.string().unwrap(), *parent);
        assert_eq!(r.string().unwrap(), *child);
        for x in t.iter().chain(q) {
            assert_eq!(r.f64().unwrap(), *x);
        }
    }
    assert_eq!(r.remaining(), 0);
    let schema = converter.ros2_schema();
    let sections: Vec<&str> = schema
        .split(&format!("{SEP}\nMSG: "))
        .map(|s| s.lines().next().unwrap_or_default())
        .collect();
    assert_eq!(
        sections,
        [
            "geometry_msgs/TransformStamped[] transforms",
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ]
    );
}

#[test]
fn constants_carry_no_data() {
    let definition = "# Levels\nuint8 DEBUG=1\nuint8 INFO=2 # informational\n\
                      string PREFIX=ros # keeps its hash\nuint8 level\nstring msg\nint16 code\n";
    let converter = Ros1ToCdr::new("rosgraph_msgs/Note", definition).unwrap();
    let ros1 = Ros1::default().u8(2).string("hi").bytes();
    let mut ros1 = ros1;
    ros1.extend((-3i16).to_le_bytes());
    let cdr = converter.convert(&ros1).unwrap();
    // level at 0, pad to 4, msg's length 3 ("hi" + NUL), "hi\0" at 8..11,
    // pad to 12, int16 at 12.
    assert_eq!(
        cdr,
        [
            0, 1, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'h', b'i', 0, 0, 0xfd, 0xff
        ]
    );
    assert_eq!(
        converter.ros2_schema(),
        "uint8 DEBUG=1\nuint8 INFO=2\nstring PREFIX=ros # keeps its hash\nuint8 level\nstring msg\nint16 code\n"
    );
}

#[test]
fn fixed_array_of_strings_has_no_length_and_aligns_what_follows() {
    let definition = "string[3] names\nfloat64 value\nchar c\nbyte b\n";
    let converter = Ros1ToCdr::new("p/Names", definition).unwrap();
    let mut ros1 = Ros1::default();
    ros1.string("a")
        .string("")
        .string("xyz")
        .f64(2.5)
        .u8(b'Z')
        .u8(0xff);
    let cdr = converter.convert(&ros1.bytes()).unwrap();
    let mut r = CdrReader::new(&cdr).unwrap();
    assert_eq!(r.string().unwrap(), "a");
    assert_eq!(r.string().unwrap(), "");
    assert_eq!(r.string().unwrap(), "xyz");
    assert_eq!(r.f64().unwrap(), 2.5);
    assert_eq!(r.u8().unwrap(), b'Z');
    assert_eq!(r.u8().unwrap(), 0xff);
    assert_eq!(r.remaining(), 0);
    assert_eq!(
        converter.ros2_schema(),
        "string[3] names\nfloat64 value\nuint8 c\nint8 b\n"
    );
}

#[test]
fn durations_are_normalised_and_empty_types_get_a_byte() {
    let definition = format!("duration d\nEmpty[] e\nint8 after\n{SEP}\nMSG: std_msgs/Empty\n");
    let converter = Ros1ToCdr::new("std_msgs/Thing", &definition).unwrap();
    let mut ros1 = Ros1::default();
    ros1.i32(1).i32(-1).u32(2).u8(9);
    let cdr = converter.convert(&ros1.bytes()).unwrap();
    let mut r = CdrReader::new(&cdr).unwrap();
    assert_eq!(r.i32().unwrap(), 0);
    assert_eq!(r.u32().unwrap(), 999_999_999);
    assert_eq!(r.u32().unwrap(), 2);
    assert_eq!(r.u8().unwrap(), 0);
    assert_eq!(r.u8().unwrap(), 0);
    assert_eq!(r.u8().unwrap(), 9);
    assert_eq!(r.remaining(), 0);
    assert!(
        converter
            .ros2_schema()
            .contains("builtin_interfaces/Duration d\n")
    );
    assert!(
        converter
            .ros2_schema()
            .contains("MSG: builtin_interfaces/Duration\n")
    );
}

#[test]
fn an_array_of_empty_values_cannot_grow_without_bound() {
    let definition = format!("Empty[] e\n{SEP}\nMSG: std_msgs/Empty\n");
    let converter = Ros1ToCdr::new("std_msgs/Many", &definition).unwrap();
    let err = converter.convert(&u32::MAX.to_le_bytes()).unwrap_err();
    assert!(err.contains("more than"), "{err}");
}

#[test]
fn every_truncation_and_any_excess_is_an_error() {
    let converters = [
        (
            Ros1ToCdr::new("sensor_msgs/JointState", &joint_state_definition()).unwrap(),
            joint_state_payload().0,
        ),
        (
            Ros1ToCdr::new("tf2_msgs/TFMessage", &tf_definition()).unwrap(),
            {
                let mut ros1 = Ros1::default();
                ros1.u32(1).header(0, 1, 2, "a").string("b");
                for _ in 0..7 {
                    ros1.f64(1.0);
                }
                ros1.bytes()
            },
        ),
    ];
    for (converter, full) in &converters {
        assert!(converter.convert(full).is_ok());
        for cut in 0..full.len() {
            let err = converter.convert(&full[..cut]).unwrap_err();
            assert!(
                err.contains("truncated") || err.contains("more than"),
                "cut at {cut}: {err}"
            );
        }
        let mut longer = full.clone();
        longer.push(0);
        let err = converter.convert(&longer).unwrap_err();
        assert!(err.contains("left over"), "{err}");
    }
}

#[test]
fn overlong_lengths_are_errors_that_name_the_field() {
    let converter = Ros1ToCdr::new("sensor_msgs/JointState", &joint_state_definition()).unwrap();
    let ros1 = Ros1::default()
        .header(0, 1, 2, "base")
        .u32(u32::MAX)
        .bytes();
    let err = converter.convert(&ros1).unwrap_err();
    assert!(
        err.contains("field `name`") && err.contains("more than"),
        "{err}"
    );
    let mut ros1 = Ros1::default().header(0, 1, 2, "").bytes();
    ros1[12..16].copy_from_slice(&1000u32.to_le_bytes());
    let err = converter.convert(&ros1).unwrap_err();
    assert!(err.contains("field `header.frame_id`"), "{err}");
}

#[test]
fn bad_definitions_are_errors_naming_the_type() {
    let err = Ros1ToCdr::new("sensor_msgs/JointState", "Header header\n").unwrap_err();
    assert!(
        err.contains("sensor_msgs/JointState") && err.contains("std_msgs/Header"),
        "{err}"
    );
    assert!(Ros1ToCdr::new("JointState", "int32 x\n").is_err());
}
