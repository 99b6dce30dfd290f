//! Damaged and hostile input: files changed on disk (flipped bytes, lengths
//! that lie, cuts) and messages whose declared sizes lie. Every reader must
//! notice damage and say so, never use it silently, never panic or abort,
//! and `recover` must keep every undamaged chunk.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::Path;

use selfsense_recorder::Error;
use selfsense_recorder::ros2msg::{
    CameraInfo, EncodedImage, Header, Image, JointState, RosMessage,
};
use selfsense_recorder::session::{
    Checksums, ChunkCompression, SessionClass, SessionDescription, SessionOverview, SessionReader,
    SessionWriter, WriterOptions, read_summary, recover, samples::read_sample_table,
};
use selfsense_recorder::topics;

/// Images a session holds, one per chunk or so.
const IMAGES: u64 = 120;

fn image(stamp: u64) -> Image {
    let (width, height) = (16, 12);
    Image {
        header: Header::new(stamp, topics::LEFT_OPTICAL_FRAME),
        height,
        width,
        encoding: "bgra8".into(),
        is_bigendian: 0,
        step: width * 4,
        data: (0..width * height * 4)
            .map(|i| (u64::from(i) + stamp) as u8)
            .collect(),
    }
}

fn joints(stamp: u64) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: vec!["left_s0".into(), "right_s0".into()],
        position: vec![0.25, -0.5],
        velocity: vec![0.0, 0.1],
        effort: vec![3.0, -3.0],
    }
}

/// A session of [`IMAGES`] images and twice as many joint states in chunks
/// of about 2 KiB, with CRCs; the number of messages it holds.
fn write_session(path: &Path, compression: ChunkCompression) -> u64 {
    write_session_with(path, compression, 0)
}

/// [`write_session`] with chunks compressed on `threads` threads beside
/// the writer's (0: on the writer's own).
fn write_session_with(path: &Path, compression: ChunkCompression, threads: usize) -> u64 {
    let description = SessionDescription::new("in_lab", SessionClass::SelfInView);
    let options = WriterOptions {
        compression,
        chunk_size_bytes: 2048,
        stream_window_bytes: 1 << 16,
        checksums: Checksums::Chunks,
        compression_threads: threads,
    };
    let mut writer = SessionWriter::create(path, &description, &options).unwrap();
    let info = CameraInfo {
        width: 16,
        height: 12,
        k: [10.0, 0.0, 8.0, 0.0, 10.0, 6.0, 0.0, 0.0, 1.0],
        ..CameraInfo::default()
    };
    writer.write(topics::LEFT_CAMERA_INFO, &info, 1).unwrap();
    let mut messages = 1;
    for i in 0..IMAGES {
        let stamp = 1_000_000_000 + i * 66_000_000;
        writer
            .write(topics::JOINT_STATES, &joints(stamp), stamp + 1_000)
            .unwrap();
        writer
            .write(
                topics::JOINT_STATES,
                &joints(stamp + 30_000_000),
                stamp + 30_001_000,
            )
            .unwrap();
        writer
            .write(topics::LEFT_IMAGE, &image(stamp), stamp + 2_000)
            .unwrap();
        messages += 3;
    }
    writer.finish().unwrap();
    messages
}

/// Every message a reader gives before it stops, and why it stopped.
fn read_all(path: &Path) -> (u64, Option<Error>) {
    let reader = match SessionReader::open(path) {
        Ok(reader) => reader,
        Err(e) => return (0, Some(e)),
    };
    let mut n = 0;
    for message in reader {
        match message {
            Ok(_) => n += 1,
            Err(e) => return (n, Some(e)),
        }
    }
    (n, None)
}

struct Damaged {
    dir: tempfile::TempDir,
    bytes: Vec<u8>,
    messages: u64,
    /// Chunk start offsets and lengths, from the summary.
    chunks: Vec<(u64, u64)>,
}

fn damaged_setup(compression: ChunkCompression) -> Damaged {
    damaged_setup_with(compression, 0)
}

fn damaged_setup_with(compression: ChunkCompression, threads: usize) -> Damaged {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let messages = write_session_with(&path, compression, threads);
    let summary = read_summary(&path).unwrap().unwrap();
    let chunks: Vec<(u64, u64)> = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect();
    assert!(chunks.len() >= 20, "{} chunks", chunks.len());
    Damaged {
        bytes: std::fs::read(&path).unwrap(),
        dir,
        messages,
        chunks,
    }
}

impl Damaged {
    fn write(&self, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let path = self.dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }
}

#[test]
fn a_flipped_byte_in_a_chunk_is_noticed_by_the_reader_and_the_overview() {
    let d = damaged_setup(ChunkCompression::None);
    let (start, len) = d.chunks[d.chunks.len() / 2];
    let mut bytes = d.bytes.clone();
    bytes[(start + len - 40) as usize] ^= 0xff;
    let path = d.write("flip.mcap", &bytes);

    let (read, error) = read_all(&path);
    assert!(read < d.messages);
    let error = error.expect("the damaged chunk stops the reader");
    assert!(matches!(error, Error::Damaged { .. }), "{error}");
    let text = error.to_string();
    assert!(
        text.contains("CRC") && text.contains("selfsense recover"),
        "{text}"
    );

    let overview = SessionOverview::scan(&path).unwrap();
    assert!(
        overview
            .damaged
            .as_deref()
            .is_some_and(|d| d.contains("CRC")),
        "{:?}",
        overview.damaged
    );
}

#[test]
fn recover_skips_a_damaged_chunk_and_keeps_every_other() {
    for (compression, threads) in [
        (ChunkCompression::None, 0),
        (ChunkCompression::Zstd, 0),
        (ChunkCompression::Lz4, 2),
        (ChunkCompression::Zstd, 3),
    ] {
        let d = damaged_setup_with(compression, threads);
        let (start, len) = d.chunks[3];
        let mut bytes = d.bytes.clone();
        bytes[(start + len - 20) as usize] ^= 0x01;
        let path = d.write("flip.mcap", &bytes);
        let out = d.dir.path().join("fixed.mcap");
        let report = recover(&path, &out).unwrap();
        assert_eq!(
            report.skipped_chunks, 1,
            "{compression:?} on {threads} threads: {report:?}"
        );
        assert!(report.input_was_complete, "{report:?}");
        // Nothing else is lost, and the file's own indexes count the loss.
        assert_eq!(
            report.messages + report.lost_messages,
            d.messages,
            "{report:?}"
        );
        assert!(
            report.lost_messages > 0 && report.lost_messages < 10,
            "{report:?}"
        );
        let (read, error) = read_all(&out);
        assert!(error.is_none(), "{error:?}");
        assert_eq!(read, report.messages);
        // The statistics and the description at the far end survive.
        let reader = SessionReader::open(&out).unwrap();
        assert_eq!(reader.description().unwrap().scene, "in_lab");
    }
}

#[test]
fn recover_keeps_the_undamaged_chunks_around_many_flips() {
    let d = damaged_setup(ChunkCompression::None);
    let mut bytes = d.bytes.clone();
    // One flip in every fourth chunk.
    let damaged: Vec<usize> = (0..d.chunks.len()).step_by(4).collect();
    for &i in &damaged {
        let (start, len) = d.chunks[i];
        bytes[(start + len / 2) as usize] ^= 0x40;
    }
    let path = d.write("flips.mcap", &bytes);
    let report = recover(&path, &d.dir.path().join("fixed.mcap")).unwrap();
    assert_eq!(report.skipped_chunks, damaged.len() as u64, "{report:?}");
    assert_eq!(
        report.messages + report.lost_messages,
        d.messages,
        "{report:?}"
    );
}

#[test]
fn a_chunk_length_that_lies_is_refused_without_allocating_it() {
    let d = damaged_setup(ChunkCompression::None);
    let (start, _) = d.chunks[5];
    let mut bytes = d.bytes.clone();
    // Byte 6 of the record: the length field's bit 44 (16 TiB more).
    bytes[start as usize + 6] ^= 0x10;
    let path = d.write("length.mcap", &bytes);

    let (_, error) = read_all(&path);
    let error = error.expect("the reader stops at the chunk");
    assert!(matches!(error, Error::Damaged { .. }), "{error}");
    let overview = SessionOverview::scan(&path).unwrap();
    assert!(overview.damaged.is_some());

    // Its header still says how long it is: nothing is lost.
    let report = recover(&path, &d.dir.path().join("fixed.mcap")).unwrap();
    assert_eq!(report.messages, d.messages, "{report:?}");
}

#[test]
fn a_chunk_whose_length_and_header_both_lie_is_skipped_to_the_next() {
    let d = damaged_setup(ChunkCompression::None);
    let (start, _) = d.chunks[5];
    let mut bytes = d.bytes.clone();
    bytes[start as usize + 6] ^= 0x10;
    // The compressed size, after the header's fixed fields and the empty
    // compression string.
    let compressed_size = start as usize + 9 + 32;
    bytes[compressed_size + 5] ^= 0x08;
    let path = d.write("lies.mcap", &bytes);
    let report = recover(&path, &d.dir.path().join("fixed.mcap")).unwrap();
    assert_eq!(report.skipped_chunks, 1, "{report:?}");
    assert_eq!(
        report.messages + report.lost_messages,
        d.messages,
        "{report:?}"
    );
}

#[test]
fn huge_lengths_inside_a_chunk_and_in_a_zstd_header_are_errors() {
    // A record inside an uncompressed chunk claiming nearly 2^64 bytes: the
    // first message record sits right after the chunk's header.
    let d = damaged_setup(ChunkCompression::None);
    let (start, _) = d.chunks[2];
    let mut bytes = d.bytes.clone();
    let first_record = start as usize + 9 + 32 + 8;
    bytes[first_record + 1..first_record + 9].copy_from_slice(&(u64::MAX - 15).to_le_bytes());
    let path = d.write("inner.mcap", &bytes);
    let (_, error) = read_all(&path);
    assert!(error.is_some());
    let report = recover(&path, &d.dir.path().join("inner-fixed.mcap")).unwrap();
    assert_eq!(report.skipped_chunks, 1, "{report:?}");

    // A zstd chunk whose uncompressed size says 2 TiB.
    let d = damaged_setup(ChunkCompression::Zstd);
    let (start, _) = d.chunks[2];
    let mut bytes = d.bytes.clone();
    let uncompressed_size = start as usize + 9 + 16;
    bytes[uncompressed_size..uncompressed_size + 8].copy_from_slice(&(1u64 << 41).to_le_bytes());
    let path = d.write("zstd.mcap", &bytes);
    let (_, error) = read_all(&path);
    assert!(error.is_some());
    assert!(SessionOverview::scan(&path).unwrap().damaged.is_some());
    let report = recover(&path, &d.dir.path().join("zstd-fixed.mcap")).unwrap();
    assert_eq!(report.skipped_chunks, 1, "{report:?}");
}

#[test]
fn recover_refuses_what_is_not_mcap_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("empty.mcap", Vec::new()),
        ("magic-only.mcap", mcap::MAGIC.to_vec()),
        ("text.mcap", b"not a recording at all".to_vec()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).unwrap();
        let out = dir.path().join(format!("{name}.fixed"));
        let error = recover(&path, &out).unwrap_err().to_string();
        assert!(error.contains("nothing was written"), "{name}: {error}");
        assert!(!out.exists(), "{name}: an output was left behind");
    }
}

#[test]
fn recover_keeps_the_whole_records_of_a_torn_last_chunk() {
    let d = damaged_setup(ChunkCompression::None);
    let (start, len) = d.chunks[10];
    // Cut in the chunk's second half: its first records are whole.
    let cut = (start + len * 3 / 4) as usize;
    let path = d.write("torn.mcap", &d.bytes[..cut]);
    let (readable, _) = read_all(&path);
    let report = recover(&path, &d.dir.path().join("fixed.mcap")).unwrap();
    assert!(report.torn_end && report.lost_data(), "{report:?}");
    assert!(report.salvaged_messages > 0, "{report:?}");
    // More than a reader that stops at the torn chunk can give.
    assert!(report.messages > readable, "{report:?} vs {readable}");
}

/// 200 seeded variants of one session: bytes flipped, lengths overwritten,
/// cuts. Reading, scanning, the sample table and `recover` either succeed
/// or give an error; none panics or aborts (an abort ends the test binary).
#[test]
fn two_hundred_damaged_variants_never_panic() {
    let d = damaged_setup(ChunkCompression::Zstd);
    let plain = damaged_setup(ChunkCompression::None);
    let mut state = 0x5EED_u64;
    let mut next = move || {
        state = selfsense_recorder::session::splitmix64(state);
        state
    };
    for variant in 0..200u64 {
        let source = if variant % 2 == 0 { &d } else { &plain };
        let mut bytes = source.bytes.clone();
        match next() % 4 {
            0 => {
                for _ in 0..=(next() % 8) {
                    let at = (next() % bytes.len() as u64) as usize;
                    bytes[at] ^= 1 << (next() % 8);
                }
            }
            1 => {
                // A length field (of a chunk, or of something inside one).
                let (start, len) = source.chunks[(next() % source.chunks.len() as u64) as usize];
                let at = (start + next() % len.min(64)) as usize;
                let value = [u64::MAX, 1 << 62, 1 << 41, 0, next()][(next() % 5) as usize];
                let end = (at + 8).min(bytes.len());
                bytes[at..end].copy_from_slice(&value.to_le_bytes()[..end - at]);
            }
            2 => {
                let cut = (next() % bytes.len() as u64) as usize;
                bytes.truncate(cut);
            }
            _ => {
                let at = (next() % bytes.len() as u64) as usize;
                let n = (next() % 64) as usize;
                let end = (at + n).min(bytes.len());
                bytes[at..end].fill(0xff);
            }
        }
        let path = source.write(&format!("v{variant}.mcap"), &bytes);
        let _ = read_all(&path);
        let _ = SessionOverview::scan(&path);
        let _ = read_sample_table(&path);
        let out = source.dir.path().join(format!("v{variant}.fixed.mcap"));
        if let Ok(report) = recover(&path, &out) {
            let (read, error) = read_all(&out);
            assert!(error.is_none(), "variant {variant}: {error:?}");
            assert_eq!(read, report.messages, "variant {variant}");
        }
        std::fs::remove_file(&path).unwrap();
        let _ = std::fs::remove_file(&out);
    }
}

#[test]
fn an_image_with_no_pixels_is_invalid_and_does_not_panic() {
    for (width, height, step) in [(0, 10, 0), (10, 0, 40), (0, 0, 0)] {
        let image = Image {
            width,
            height,
            step,
            encoding: "rgba8".into(),
            ..Image::default()
        };
        let error = image.validate().unwrap_err().to_string();
        assert!(error.contains("no pixels"), "{error}");
        assert!(image.to_rgb8().is_err());
        assert!(EncodedImage::from_image(&image).validate().is_err());
    }
}

#[test]
fn a_received_image_declaring_a_terabyte_reserves_what_arrives() {
    // What a DDS reader deserialises: height = step = 2^20, no pixels. The
    // declared 1 TiB must not be reserved (that aborts the process).
    for (height, step) in [(1u32 << 20, 1u32 << 20), (u32::MAX, u32::MAX)] {
        let lie = Image {
            header: Header::new(5, "cam"),
            height,
            width: 1,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step,
            data: Vec::new(),
        };
        let wire = cdr_encoding::to_vec::<Image, byteorder::LittleEndian>(&lie).unwrap();
        let (received, _) =
            cdr_encoding::from_bytes::<EncodedImage, byteorder::LittleEndian>(&wire).unwrap();
        assert_eq!(received.data_len, 0);
        let error = received.validate().unwrap_err().to_string();
        assert!(error.contains("data bytes"), "{error}");
        assert!(received.cdr().len() < 4096);
        assert_eq!(Image::from_cdr(received.cdr()).unwrap(), lie);
    }
}

#[test]
fn camera_info_sizes_and_intrinsics_are_checked() {
    let good = CameraInfo {
        width: 1280,
        height: 720,
        k: [700.0, 0.0, 640.0, 0.0, 700.0, 360.0, 0.0, 0.0, 1.0],
        ..CameraInfo::default()
    };
    good.validate().unwrap();
    let cases = [
        CameraInfo {
            width: 0,
            ..good.clone()
        },
        CameraInfo {
            width: 1,
            height: 100_000,
            ..good.clone()
        },
        CameraInfo {
            width: 1,
            height: 720,
            ..good.clone()
        },
        CameraInfo {
            k: [0.0, 0.0, 640.0, 0.0, 700.0, 360.0, 0.0, 0.0, 1.0],
            ..good.clone()
        },
        CameraInfo {
            k: [f64::NAN, 0.0, 640.0, 0.0, 700.0, 360.0, 0.0, 0.0, 1.0],
            ..good.clone()
        },
    ];
    for case in cases {
        assert!(case.validate().is_err(), "{case:?}");
    }
}

#[test]
fn images_in_the_session_messages_round_trip() {
    // The fixture itself is sound: every message reads and decodes.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let messages = write_session(&path, ChunkCompression::Lz4);
    let mut n = 0;
    for message in SessionReader::open(&path).unwrap() {
        let message = message.unwrap();
        if message.is::<Image>() {
            let image: Image = message.decode().unwrap();
            image.validate().unwrap();
        }
        n += 1;
    }
    assert_eq!(n, messages);
}

#[test]
fn a_string_length_inside_a_record_that_lies_is_damage_not_an_allocation() {
    // The session description (a Metadata record, right after the header):
    // its name's length claims 4 GiB of a record of a few hundred bytes.
    let d = damaged_setup(ChunkCompression::None);
    let mut bytes = d.bytes.clone();
    let header_len = u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    let metadata = 8 + 9 + header_len;
    assert_eq!(
        bytes[metadata], 0x0c,
        "a Metadata record follows the header"
    );
    bytes[metadata + 9..metadata + 13].copy_from_slice(&u32::MAX.to_le_bytes());
    let path = d.write("string.mcap", &bytes);
    let error = SessionReader::open(&path)
        .err()
        .expect("refused")
        .to_string();
    assert!(error.contains("longer than the record"), "{error}");
    let out = d.dir.path().join("string-fixed.mcap");
    let report = recover(&path, &out).unwrap();
    assert!(report.lost_data(), "{report:?}");
    assert!(report.messages > 0, "{report:?}");
}

#[test]
fn a_session_compressed_on_a_pool_and_cut_short_recovers_every_whole_chunk() {
    // The pool writes chunks in their order, each with its schema and
    // channel records: a file cut at a chunk's start keeps every chunk
    // before it, readable on its own.
    let d = damaged_setup_with(ChunkCompression::Lz4, 2);
    let (cut_at, _) = d.chunks[10];
    let path = d.write("cut.mcap", &d.bytes[..cut_at as usize]);
    let out = d.dir.path().join("cut-fixed.mcap");
    let report = recover(&path, &out).unwrap();
    assert!(!report.input_was_complete, "{report:?}");
    assert_eq!(report.skipped_chunks, 0, "{report:?}");
    // Each chunk of this session holds 2 048 bytes or a little more: a
    // few messages, at least one.
    assert!(
        report.messages >= 10 && report.messages < d.messages,
        "{report:?}"
    );
    let (read, error) = read_all(&out);
    assert!(error.is_none(), "{error:?}");
    assert_eq!(read, report.messages);
}
