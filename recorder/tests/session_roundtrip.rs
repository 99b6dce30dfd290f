//! Writer and streaming reader agree, for every compression.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_recorder::ros2msg::{CameraInfo, Header, Image, JointState, SyncedSample};
use selfsense_recorder::session::{
    Checksums, ChunkCompression, PARALLEL_HASH_BYTES, RecordingStatistics, SessionClass,
    SessionDescription, SessionOverview, SessionReader, SessionWriter, TopicCounts, WriterOptions,
    read_layout,
};
use selfsense_recorder::topics;

/// The first image's stamp. That image is frame-sized, large enough to be
/// hashed beside its write (`PARALLEL_HASH_BYTES`); the others are tiny.
const FIRST_IMAGE: u64 = 1_000_000_000 + 2_000_000;

fn image(stamp: u64) -> Image {
    let (width, height) = if stamp == FIRST_IMAGE {
        (640, 480)
    } else {
        (6, 4)
    };
    let len = width as usize * height as usize * 4;
    Image {
        header: Header::new(stamp, topics::LEFT_OPTICAL_FRAME),
        height,
        width,
        encoding: "bgra8".into(),
        is_bigendian: 0,
        step: width * 4,
        data: (0..len).map(|i| (i as u64 + stamp) as u8).collect(),
    }
}

fn joints(stamp: u64) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: vec!["left_s0".into(), "right_s0".into()],
        position: vec![stamp as f64 * 1e-9, -0.5],
        velocity: vec![0.0, 0.1],
        effort: vec![3.0, -3.0],
    }
}

fn write_session(path: &std::path::Path, compression: ChunkCompression) -> SessionDescription {
    write_session_checked(path, compression, Checksums::default())
}

fn write_session_checked(
    path: &std::path::Path,
    compression: ChunkCompression,
    checksums: Checksums,
) -> SessionDescription {
    write_session_with(path, compression, checksums, 0)
}

fn write_session_with(
    path: &std::path::Path,
    compression: ChunkCompression,
    checksums: Checksums,
    compression_threads: usize,
) -> SessionDescription {
    let mut description = SessionDescription::new("front_towel", SessionClass::Mixed);
    description.meta.insert("operator".into(), "test".into());
    let options = WriterOptions {
        compression,
        chunk_size_bytes: 1024,
        // Several windows pushed to the disk and dropped from the cache
        // while the writer still seeks back to fill in chunk headers.
        stream_window_bytes: 4096,
        checksums,
        compression_threads,
    };
    let mut writer = SessionWriter::create(path, &description, &options).unwrap();
    writer
        .write(topics::LEFT_CAMERA_INFO, &CameraInfo::default(), 1)
        .unwrap();
    for i in 0..50u64 {
        let stamp = 1_000_000_000 + i * 10_000_000;
        let j = writer
            .write(topics::JOINT_STATES, &joints(stamp), stamp + 1_000)
            .unwrap();
        if i % 3 == 0 {
            let img = writer
                .write(
                    topics::LEFT_IMAGE,
                    &image(stamp + 2_000_000),
                    stamp + 3_000_000,
                )
                .unwrap();
            let sample = SyncedSample {
                header: Header::new(img.publish_time_nanos, topics::LEFT_OPTICAL_FRAME),
                image_topic: img.topic,
                image_sequence: img.sequence,
                image_log_time: img.log_time_nanos,
                joint_topic: j.topic,
                joint_sequence: j.sequence,
                joint_log_time: j.log_time_nanos,
                skew_nanos: j.publish_time_nanos as i64 - img.publish_time_nanos as i64,
            };
            writer
                .write(topics::SAMPLES, &sample, img.log_time_nanos)
                .unwrap();
        }
        if i % 10 == 9 {
            writer.flush().unwrap();
        }
    }
    let mut stats = RecordingStatistics::default();
    stats.topics.insert(
        topics::LEFT_IMAGE.into(),
        TopicCounts {
            received: 18,
            dropped: 1,
            malformed: 0,
            lost: 4,
        },
    );
    writer.write_statistics(&stats).unwrap();
    writer.finish().unwrap();
    description
}

#[test]
fn every_compression_reads_back() {
    for compression in [
        ChunkCompression::None,
        ChunkCompression::Lz4,
        ChunkCompression::Zstd,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        let description = write_session(&path, compression);
        let mut reader = SessionReader::open(&path).unwrap();
        assert_eq!(reader.require_description().unwrap(), &description);
        let (mut images, mut joint_msgs, mut samples) = (0, 0, 0);
        let mut last_joint_seq = None;
        for message in reader.by_ref() {
            let message = message.unwrap();
            match message.channel.topic.as_str() {
                topics::LEFT_IMAGE => {
                    let img: Image = message.decode().unwrap();
                    assert_eq!(message.publish_time_nanos, img.header.stamp.as_nanos());
                    assert_eq!(img, image(img.header.stamp.as_nanos()));
                    images += 1;
                }
                topics::JOINT_STATES => {
                    let js: JointState = message.decode().unwrap();
                    assert_eq!(js, joints(js.header.stamp.as_nanos()));
                    assert_eq!(message.log_time_nanos, js.header.stamp.as_nanos() + 1_000);
                    assert_eq!(last_joint_seq.map_or(0, |s: u32| s + 1), message.sequence);
                    last_joint_seq = Some(message.sequence);
                    joint_msgs += 1;
                }
                topics::SAMPLES => {
                    let s: SyncedSample = message.decode().unwrap();
                    assert_eq!(s.skew_nanos, -2_000_000);
                    samples += 1;
                }
                _ => {}
            }
        }
        assert_eq!((images, joint_msgs, samples), (17, 50, 17));
        assert_eq!(reader.statistics().unwrap().total_dropped(), 1);

        let layout = read_layout(&path)
            .unwrap()
            .expect("finished file has a summary");
        let expected = match compression {
            ChunkCompression::None => "",
            ChunkCompression::Lz4 => "lz4",
            ChunkCompression::Zstd => "zstd",
        };
        assert_eq!(layout.compressions, vec![expected.to_owned()]);
        assert!(layout.chunks >= 5, "flushes end chunks: {layout:?}");
    }
}

#[test]
fn checksums_catch_a_flipped_byte_and_can_be_left_out() {
    assert!(image(FIRST_IMAGE).data.len() > PARALLEL_HASH_BYTES);
    for checksums in [Checksums::Chunks, Checksums::All, Checksums::None] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.mcap");
        write_session_checked(&path, ChunkCompression::None, checksums);
        let mut bytes = std::fs::read(&path).unwrap();

        let (mut chunk_crcs, mut data_section_crc) = (Vec::new(), None);
        for record in mcap::read::LinearReader::new(&bytes).unwrap() {
            match record.unwrap() {
                mcap::records::Record::Chunk { header, .. } => {
                    chunk_crcs.push(header.uncompressed_crc);
                }
                mcap::records::Record::DataEnd(end) => {
                    data_section_crc = Some(end.data_section_crc);
                }
                _ => {}
            }
        }
        assert!(chunk_crcs.len() >= 5, "{chunk_crcs:?}");
        // 0 is the format's "not computed".
        assert_eq!(
            chunk_crcs.iter().all(|&crc| crc != 0),
            checksums != Checksums::None,
            "{checksums:?}: {chunk_crcs:?}"
        );
        assert_eq!(
            data_section_crc.map(|crc| crc != 0),
            Some(checksums == Checksums::All),
            "{checksums:?}: {data_section_crc:?}"
        );
        let layout = read_layout(&path).unwrap().unwrap();
        assert_eq!(
            (
                layout.checksummed_chunks == layout.chunks,
                layout.data_section_crc
            ),
            (checksums != Checksums::None, checksums == Checksums::All),
            "{checksums:?}: {layout:?}"
        );
        // What the file carries is what the reader computes from its bytes
        // (the frame was hashed on a second thread as it was written).
        let mut reader = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default()
                .with_validate_chunk_crcs(true)
                .with_validate_data_section_crc(true)
                .with_validate_summary_section_crc(true),
        );
        let mut fed = 0;
        while let Some(event) = reader.next_event() {
            match event.unwrap_or_else(|e| panic!("{checksums:?}: {e}")) {
                mcap::sans_io::LinearReadEvent::ReadRequest(n) => {
                    let n = n.min(bytes.len() - fed);
                    reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                    reader.notify_read(n);
                    fed += n;
                }
                mcap::sans_io::LinearReadEvent::Record { .. } => {}
            }
        }

        // Every message reads back either way.
        let messages = SessionReader::open(&path).unwrap().count();
        assert_eq!(
            messages,
            1 + 50 + 17 + 17,
            "camera info, joints, images, samples"
        );

        // One pixel of the frame flipped on the disk, past its first MiB:
        // with checksums `recover` reports the chunk lost; without, the
        // damage goes through.
        let pixels = image(FIRST_IMAGE).data;
        let at = bytes
            .windows(pixels.len())
            .position(|w| w == pixels.as_slice())
            .expect("the first image's pixels are in the file");
        bytes[at + (1 << 20) + 10] ^= 0xff;
        let damaged = dir.path().join("damaged.mcap");
        std::fs::write(&damaged, &bytes).unwrap();
        let report =
            selfsense_recorder::session::recover(&damaged, &dir.path().join("out.mcap")).unwrap();
        assert_eq!(
            report.lost_data(),
            checksums != Checksums::None,
            "{checksums:?}: {report:?}"
        );
        if checksums == Checksums::None {
            let first = SessionReader::open(&dir.path().join("out.mcap"))
                .unwrap()
                .map(Result::unwrap)
                .find(|m| m.channel.topic == topics::LEFT_IMAGE)
                .unwrap();
            let first: Image = first.decode().unwrap();
            assert!(first.data != pixels, "the flipped byte is not noticed");
        }
    }
}

#[test]
fn overview_counts_rates_and_skew() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_session(&path, ChunkCompression::Zstd);
    let overview = SessionOverview::scan(&path).unwrap();
    assert!(overview.finished);
    assert_eq!(overview.sample_count, 17);
    let skew = overview.skew.unwrap();
    assert_eq!((skew.p50_nanos, skew.max_nanos), (2_000_000, 2_000_000));
    let joints = overview
        .channels
        .iter()
        .find(|c| c.topic == topics::JOINT_STATES)
        .unwrap();
    assert_eq!(joints.count, 50);
    assert!((joints.rate_hz - 100.0).abs() < 0.01, "{}", joints.rate_hz);
    assert_eq!(joints.schema_name, "sensor_msgs/msg/JointState");
}

#[test]
fn existing_output_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    std::fs::write(&path, b"precious").unwrap();
    let description = SessionDescription::new("x", SessionClass::SelfInView);
    let err = SessionWriter::create(&path, &description, &WriterOptions::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("already exists"), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
}

#[test]
fn unfinished_file_streams_up_to_the_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let description = SessionDescription::new("in_lab", SessionClass::SelfInView);
    let mut writer = SessionWriter::create(&path, &description, &WriterOptions::default()).unwrap();
    for i in 0..10 {
        writer.write(topics::JOINT_STATES, &joints(i), i).unwrap();
    }
    writer.flush().unwrap();
    // Simulate a crash: the process dies without finish().
    std::mem::forget(writer);
    assert_eq!(read_layout(&path).unwrap(), None);
    let mut reader = SessionReader::open(&path).unwrap();
    assert_eq!(reader.require_description().unwrap().scene, "in_lab");
    let read: Vec<_> = reader.by_ref().take_while(Result::is_ok).collect();
    assert_eq!(read.len(), 10);
}

#[test]
fn a_file_that_is_not_mcap_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    std::fs::write(&path, b"hello, this is not a recording").unwrap();
    let err = SessionReader::open(&path).err().unwrap().to_string();
    assert!(
        err.contains("notes.txt") && err.contains("recover"),
        "{err}"
    );
}

/// Every message as the MCAP crate reads it in file order (its chunk CRCs
/// and the data section's checked): topic, sequence, times and payload.
fn mcap_messages(bytes: &[u8]) -> Vec<(String, u32, u64, u64, Vec<u8>)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.publish_time,
                m.data.into_owned(),
            )
        })
        .collect()
}

#[test]
fn chunks_compressed_on_a_pool_hold_what_the_mcap_writer_writes_and_index_it() {
    for compression in [ChunkCompression::Lz4, ChunkCompression::Zstd] {
        for checksums in [Checksums::Chunks, Checksums::All, Checksums::None] {
            let dir = tempfile::tempdir().unwrap();
            let (crate_path, pool_path) =
                (dir.path().join("crate.mcap"), dir.path().join("pool.mcap"));
            let _ = write_session_with(&crate_path, compression, checksums, 0);
            let description = write_session_with(&pool_path, compression, checksums, 3);
            let (by_crate, by_pool) = (
                std::fs::read(&crate_path).unwrap(),
                std::fs::read(&pool_path).unwrap(),
            );
            let what = format!("{compression:?}, {checksums:?}");
            let messages = mcap_messages(&by_pool);
            assert_eq!(messages, mcap_messages(&by_crate), "{what}");

            // The summary, as the MCAP crate reads it.
            let summary = mcap::Summary::read(&by_pool).unwrap().unwrap();
            let reference = mcap::Summary::read(&by_crate).unwrap().unwrap();
            let (stats, expected) = (
                summary.stats.clone().unwrap(),
                reference.stats.clone().unwrap(),
            );
            assert_eq!(stats.message_count, expected.message_count, "{what}");
            assert_eq!(
                stats.channel_message_counts, expected.channel_message_counts,
                "{what}"
            );
            assert_eq!(stats.metadata_count, expected.metadata_count, "{what}");
            assert_eq!(stats.attachment_count, expected.attachment_count, "{what}");
            assert_eq!(
                (stats.message_start_time, stats.message_end_time),
                (expected.message_start_time, expected.message_end_time),
                "{what}"
            );
            assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
            assert!(summary.chunk_indexes.len() >= 10, "{what}: {stats:?}");
            let topics = |s: &mcap::Summary| {
                let mut t: Vec<String> = s.channels.values().map(|c| c.topic.clone()).collect();
                t.sort();
                t
            };
            assert_eq!(topics(&summary), topics(&reference), "{what}");
            assert_eq!(
                summary.metadata_indexes.len(),
                reference.metadata_indexes.len()
            );
            assert_eq!(
                summary.attachment_indexes.len(),
                reference.attachment_indexes.len()
            );

            // Every chunk index and message index points at its message.
            let mut indexed = 0;
            for chunk in &summary.chunk_indexes {
                assert_eq!(
                    chunk.compression,
                    if compression == ChunkCompression::Lz4 {
                        "lz4"
                    } else {
                        "zstd"
                    }
                );
                let indexes = summary.read_message_indexes(&by_pool, chunk).unwrap();
                for (channel, entries) in indexes {
                    for entry in entries {
                        let m = summary.seek_message(&by_pool, chunk, &entry).unwrap();
                        assert_eq!(m.channel.id, channel.id);
                        assert_eq!(m.log_time, entry.log_time);
                        assert!(
                            (chunk.message_start_time..=chunk.message_end_time)
                                .contains(&m.log_time)
                        );
                        indexed += 1;
                    }
                }
            }
            assert_eq!(indexed, messages.len(), "{what}");

            // Our reader, the description and the statistics.
            let mut reader = SessionReader::open(&pool_path).unwrap();
            assert_eq!(reader.require_description().unwrap(), &description);
            assert_eq!(reader.by_ref().count(), messages.len());
            let overview = SessionOverview::scan(&pool_path).unwrap();
            let layout = overview.layout.unwrap();
            assert_eq!(
                layout.checksummed_chunks == layout.chunks,
                checksums != Checksums::None,
                "{what}: {layout:?}"
            );
            assert_eq!(
                overview.statistics.unwrap().topics[topics::LEFT_IMAGE].dropped,
                1
            );
        }
    }
}
