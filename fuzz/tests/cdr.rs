//! The CDR decoders of every message type a session holds, and the image
//! form the DDS readers deserialise into, on real encodings changed by the
//! fuzzer: a value or an error, never a panic or an abort.

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_recorder::ros2msg::{
    CameraInfo, CompressedImage, EncodedImage, GroundTruth, Header, Image, JointState, RosMessage,
    SyncedSample,
};

/// One real message of each type, CDR-encoded as the recorder stores it.
fn seeds() -> Vec<Vec<u8>> {
    let header = Header::new(1_700_000_000_000_000_000, "left_camera_optical_frame");
    let image = Image {
        header: header.clone(),
        height: 4,
        width: 6,
        encoding: "bgra8".into(),
        is_bigendian: 0,
        step: 24,
        data: (0..96).collect(),
    };
    vec![
        image.to_cdr(),
        CompressedImage {
            header: header.clone(),
            format: "jpeg".into(),
            data: vec![0xff, 0xd8, 0xff, 0xe0, 1, 2, 3],
        }
        .to_cdr(),
        CameraInfo {
            header: header.clone(),
            width: 1280,
            height: 720,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.0],
            k: [700.0, 0.0, 640.0, 0.0, 700.0, 360.0, 0.0, 0.0, 1.0],
            ..CameraInfo::default()
        }
        .to_cdr(),
        JointState {
            header: header.clone(),
            name: vec!["left_s0".into(), "left_s1".into()],
            position: vec![0.1, 0.2],
            velocity: vec![0.0, 0.5],
            effort: vec![1.0, -1.0],
        }
        .to_cdr(),
        SyncedSample {
            header: header.clone(),
            image_topic: "/zed/zed_node/left/image_rect_color".into(),
            image_sequence: 7,
            image_log_time: 11,
            joint_topic: "/robot/joint_states".into(),
            joint_sequence: 9,
            joint_log_time: 12,
            skew_nanos: -3,
        }
        .to_cdr(),
        GroundTruth {
            header,
            image_topic: "/zed/zed_node/left/image_rect_color".into(),
            image_sequence: 7,
            part: vec!["left_arm".into()],
            visible_pixels: vec![120],
            visible_fraction: vec![0.25],
            is_self: true,
        }
        .to_cdr(),
    ]
}

/// Decodes `bytes` as every type; whatever decodes is also validated and,
/// for images, converted, as the readers do next.
fn decode_all(bytes: &[u8]) {
    if let Ok(image) = Image::from_cdr(bytes)
        && image.validate().is_ok()
    {
        let rgb = image.to_rgb8().expect("a valid image converts");
        assert_eq!(rgb.len(), image.width as usize * image.height as usize * 3);
    }
    let _ = CompressedImage::from_cdr(bytes);
    if let Ok(info) = CameraInfo::from_cdr(bytes) {
        let _ = info.validate();
    }
    if let Ok(joints) = JointState::from_cdr(bytes) {
        let _ = joints.validate();
    }
    let _ = SyncedSample::from_cdr(bytes);
    let _ = GroundTruth::from_cdr(bytes);
    // What a DDS reader gives the recorder: the payload after the
    // encapsulation header, deserialised by the middleware's CDR crate.
    if bytes.len() >= 4 {
        let body = &bytes[4..];
        if let Ok((image, _)) =
            cdr_encoding::from_bytes::<EncodedImage, byteorder::LittleEndian>(body)
        {
            let _ = image.validate();
            assert!(image.cdr().len() <= body.len() + 4 + 128 + image.encoding.len());
        }
    }
}

#[test]
fn cdr_decoders() {
    let seeds = seeds();
    for seed in &seeds {
        decode_all(seed);
    }
    check!()
        .with_type::<(u8, Vec<Mutation>)>()
        .for_each(|(which, mutations)| {
            let seed = &seeds[usize::from(*which) % seeds.len()];
            decode_all(&mutated(seed, mutations));
        });
}

#[test]
fn cdr_decoders_on_raw_bytes() {
    check!().for_each(decode_all);
}
