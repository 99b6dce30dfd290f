//! Round-trip property tests of the CDR encoders and decoders: random field
//! values, empty and long arrays, unicode frame ids.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use proptest::collection::vec;
use proptest::prelude::*;
use selfsense_recorder::ros2msg::{
    CameraInfo, CdrError, CompressedImage, EncodedImage, GroundTruth, Header, Image, JointState,
    RegionOfInterest, RosMessage, SyncedSample, Time,
};

fn header() -> impl Strategy<Value = Header> {
    (any::<i32>(), 0u32..1_000_000_000, ".{0,40}").prop_map(|(sec, nanosec, frame_id)| Header {
        stamp: Time { sec, nanosec },
        frame_id,
    })
}

/// Finite or not: CDR must carry any bit pattern, NaN included.
fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>(),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-0.0)
    ]
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn image_round_trips(
        header in header(),
        height in any::<u32>(),
        width in any::<u32>(),
        encoding in "[a-z0-9]{0,8}",
        is_bigendian in any::<u8>(),
        step in any::<u32>(),
        data in prop_oneof![vec(any::<u8>(), 0..16), vec(any::<u8>(), 5000..20000)],
    ) {
        let image = Image { header, height, width, encoding, is_bigendian, step, data };
        prop_assert_eq!(Image::from_cdr(&image.to_cdr()).unwrap(), image);
    }

    #[test]
    fn compressed_image_round_trips(header in header(), format in ".{0,20}", data in vec(any::<u8>(), 0..3000)) {
        let image = CompressedImage { header, format, data };
        prop_assert_eq!(CompressedImage::from_cdr(&image.to_cdr()).unwrap(), image);
    }

    #[test]
    fn joint_state_round_trips(
        header in header(),
        joints in vec((".{0,16}", float(), float(), float()), 0..40),
        drop_velocity in any::<bool>(),
    ) {
        let message = JointState {
            header,
            name: joints.iter().map(|j| j.0.clone()).collect(),
            position: joints.iter().map(|j| j.1).collect(),
            velocity: if drop_velocity { vec![] } else { joints.iter().map(|j| j.2).collect() },
            effort: joints.iter().map(|j| j.3).collect(),
        };
        let back = JointState::from_cdr(&message.to_cdr()).unwrap();
        prop_assert_eq!(&back.header, &message.header);
        prop_assert_eq!(&back.name, &message.name);
        prop_assert!(same_bits(&back.position, &message.position));
        prop_assert!(same_bits(&back.velocity, &message.velocity));
        prop_assert!(same_bits(&back.effort, &message.effort));
    }

    #[test]
    fn camera_info_round_trips(
        header in header(),
        size in (any::<u32>(), any::<u32>()),
        model in "[a-z_]{0,12}",
        d in vec(-10.0f64..10.0, 0..14),
        k in vec(-2000.0f64..2000.0, 9),
        p in vec(-2000.0f64..2000.0, 12),
        roi in (any::<u32>(), any::<u32>(), any::<u32>(), any::<u32>(), any::<bool>()),
    ) {
        let info = CameraInfo {
            header,
            height: size.0,
            width: size.1,
            distortion_model: model,
            d,
            k: k.clone().try_into().unwrap(),
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: p.try_into().unwrap(),
            binning_x: 1,
            binning_y: 2,
            roi: RegionOfInterest { x_offset: roi.0, y_offset: roi.1, height: roi.2, width: roi.3, do_rectify: roi.4 },
        };
        prop_assert_eq!(CameraInfo::from_cdr(&info.to_cdr()).unwrap(), info);
    }

    #[test]
    fn synced_sample_round_trips(header in header(), topic in ".{0,30}", a in any::<u32>(), b in any::<u64>(), skew in any::<i64>()) {
        let sample = SyncedSample {
            header,
            image_topic: topic.clone(),
            image_sequence: a,
            image_log_time: b,
            joint_topic: topic,
            joint_sequence: a.wrapping_add(1),
            joint_log_time: b.wrapping_add(1),
            skew_nanos: skew,
        };
        prop_assert_eq!(SyncedSample::from_cdr(&sample.to_cdr()).unwrap(), sample);
    }

    #[test]
    fn ground_truth_round_trips(header in header(), parts in vec((".{0,12}", any::<u32>(), 0.0f64..1.0), 0..6), is_self in any::<bool>()) {
        let truth = GroundTruth {
            header,
            image_topic: "/zed/zed_node/left/image_rect_color".into(),
            image_sequence: 7,
            part: parts.iter().map(|p| p.0.clone()).collect(),
            visible_pixels: parts.iter().map(|p| p.1).collect(),
            visible_fraction: parts.iter().map(|p| p.2).collect(),
            is_self,
        };
        prop_assert_eq!(GroundTruth::from_cdr(&truth.to_cdr()).unwrap(), truth);
    }

    /// Any prefix of a valid payload is an error, never a panic or a bogus success
    /// that reads past the end.
    #[test]
    fn truncated_payloads_are_errors(cut in 0usize..200) {
        let message = JointState {
            header: Header::new(5, "base"),
            name: vec!["left_s0".into(), "left_s1".into()],
            position: vec![0.5, -0.5],
            velocity: vec![0.0, 0.1],
            effort: vec![1.0, 2.0],
        };
        let payload = message.to_cdr();
        let cut = cut.min(payload.len() - 1);
        prop_assert!(JointState::from_cdr(&payload[..cut]).is_err());
    }

    /// Random bytes never panic the decoders.
    #[test]
    fn garbage_never_panics(mut bytes in vec(any::<u8>(), 0..300)) {
        if bytes.len() >= 4 {
            bytes[..4].copy_from_slice(&[0, 1, 0, 0]);
        }
        let _ = Image::from_cdr(&bytes);
        let _ = JointState::from_cdr(&bytes);
        let _ = CameraInfo::from_cdr(&bytes);
    }
}

#[test]
fn known_layout_of_a_joint_state() {
    // Hand-computed: header (sec, nanosec, frame "a"), one name "j", one position.
    let message = JointState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "a".into(),
        },
        name: vec!["j".into()],
        position: vec![1.0],
        velocity: vec![],
        effort: vec![],
    };
    let expected: Vec<u8> = [
        &[0u8, 1, 0, 0][..],                // encapsulation
        &[1, 0, 0, 0, 2, 0, 0, 0],          // sec, nanosec
        &[2, 0, 0, 0, b'a', 0],             // frame_id
        &[0, 0],                            // pad to 4
        &[1, 0, 0, 0, 2, 0, 0, 0, b'j', 0], // name: len 1, "j\0"
        &[0, 0],                            // pad to 4
        &[1, 0, 0, 0],                      // position len (offset 28)
        &1.0f64.to_le_bytes(),              // offset 32, already 8-aligned
        &[0, 0, 0, 0],                      // velocity len
        &[0, 0, 0, 0],                      // effort len
    ]
    .concat();
    assert_eq!(message.to_cdr(), expected);
}

#[test]
fn mismatched_arrays_and_nan_fail_validation() {
    let mut message = JointState {
        header: Header::default(),
        name: vec!["a".into(), "b".into()],
        position: vec![0.0],
        velocity: vec![],
        effort: vec![],
    };
    assert!(matches!(message.validate(), Err(CdrError::Inconsistent(_))));
    message.position = vec![0.0, f64::NAN];
    let err = message.validate().unwrap_err().to_string();
    assert!(err.contains("\"b\""), "{err}");
}

#[test]
fn unknown_image_encoding_is_reported() {
    let image = Image {
        encoding: "yuv422_yuy2".into(),
        ..Image::default()
    };
    let err = image.validate().unwrap_err().to_string();
    assert!(err.contains("yuv422_yuy2"), "{err}");
}

#[test]
fn big_endian_payloads_decode() {
    let mut payload = vec![0u8, 0, 0, 0];
    payload.extend_from_slice(&7i32.to_be_bytes());
    payload.extend_from_slice(&9u32.to_be_bytes());
    payload.extend_from_slice(&1u32.to_be_bytes());
    payload.push(0);
    // CompressedImage: header, then format "" (len 1, NUL), then data len 0.
    payload.extend_from_slice(&[0, 0, 0]);
    payload.extend_from_slice(&1u32.to_be_bytes());
    payload.push(0);
    payload.extend_from_slice(&[0, 0, 0]);
    payload.extend_from_slice(&0u32.to_be_bytes());
    let image = CompressedImage::from_cdr(&payload).unwrap();
    assert_eq!(image.header.stamp, Time { sec: 7, nanosec: 9 });
    assert!(image.data.is_empty());
}

/// Our encoder and `RustDDS`'s serde-based CDR serializer (what `ros2-client`
/// puts on the wire) produce the same bytes, and each decodes the other's.
mod against_rustdds {
    use super::*;
    use byteorder::LittleEndian;

    fn agree<M>(message: &M)
    where
        M: RosMessage
            + serde::Serialize
            + serde::de::DeserializeOwned
            + PartialEq
            + std::fmt::Debug,
    {
        let ours = message.to_cdr();
        let theirs = cdr_encoding::to_vec::<M, LittleEndian>(message).unwrap();
        assert_eq!(&ours[4..], &theirs[..], "{}", M::TYPE_NAME);
        let (decoded, _) = cdr_encoding::from_bytes::<M, LittleEndian>(&ours[4..]).unwrap();
        assert_eq!(&decoded, message);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn joint_states_agree(header in header(), joints in vec((".{0,16}", -4.0f64..4.0), 0..20)) {
            agree(&JointState {
                header,
                name: joints.iter().map(|j| j.0.clone()).collect(),
                position: joints.iter().map(|j| j.1).collect(),
                velocity: joints.iter().map(|j| j.1 * 2.0).collect(),
                effort: vec![],
            });
        }

        #[test]
        fn images_agree(header in header(), data in vec(any::<u8>(), 0..500), w in 0u32..100) {
            agree(&Image { header, height: 2, width: w, encoding: "bgra8".into(), is_bigendian: 0, step: w * 4, data });
        }

        /// What the recorder's DDS readers receive an image as: from the
        /// wire (either byte order) straight to our CDR form, byte for byte
        /// what our encoder writes for the same image.
        #[test]
        fn images_received_encoded_are_our_encoding(header in header(), data in vec(any::<u8>(), 0..500), w in 0u32..100, big in any::<bool>()) {
            let image = Image { header, height: 3, width: w, encoding: "rgb8".into(), is_bigendian: 0, step: w * 3, data };
            let received: EncodedImage = if big {
                let wire = cdr_encoding::to_vec::<Image, byteorder::BigEndian>(&image).unwrap();
                cdr_encoding::from_bytes::<EncodedImage, byteorder::BigEndian>(&wire).unwrap().0
            } else {
                let wire = cdr_encoding::to_vec::<Image, LittleEndian>(&image).unwrap();
                cdr_encoding::from_bytes::<EncodedImage, LittleEndian>(&wire).unwrap().0
            };
            prop_assert_eq!(received.cdr(), &image.to_cdr()[..]);
            prop_assert_eq!(received.data_len, image.data.len());
            prop_assert_eq!(&received.header, &image.header);
            prop_assert_eq!(received.decode().unwrap(), image.clone());
            prop_assert_eq!(received.validate().is_ok(), image.validate().is_ok());
            prop_assert_eq!(EncodedImage::from_image(&image), received);
            // Cut short anywhere, it is an error, never a panic.
            let wire = cdr_encoding::to_vec::<Image, LittleEndian>(&image).unwrap();
            let cut = wire.len() / 2;
            prop_assert!(cdr_encoding::from_bytes::<EncodedImage, LittleEndian>(&wire[..cut]).is_err() || cut == 0);
        }

        #[test]
        fn camera_infos_agree(header in header(), d in vec(-1.0f64..1.0, 0..6), f in 100.0f64..2000.0) {
            agree(&CameraInfo {
                header,
                height: 720,
                width: 1280,
                distortion_model: "plumb_bob".into(),
                d,
                k: [f, 0.0, 640.0, 0.0, f, 360.0, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [f, 0.0, 640.0, -0.12 * f, 0.0, f, 360.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                binning_x: 0,
                binning_y: 0,
                roi: RegionOfInterest::default(),
            });
        }

        #[test]
        fn ground_truth_and_samples_agree(header in header(), n in 0u32..1000, flag in any::<bool>()) {
            agree(&GroundTruth {
                header: header.clone(),
                image_topic: "/zed/zed_node/left/image_rect_color".into(),
                image_sequence: n,
                part: vec!["left_arm".into(), "left_gripper".into()],
                visible_pixels: vec![n, n / 2],
                visible_fraction: vec![0.1, 0.05],
                is_self: flag,
            });
            agree(&SyncedSample {
                header,
                image_topic: "/a".into(),
                image_sequence: n,
                image_log_time: u64::from(n) * 7,
                joint_topic: "/robot/joint_states".into(),
                joint_sequence: n + 1,
                joint_log_time: 5,
                skew_nanos: -i64::from(n),
            });
        }
    }
}
