//! Bad input and faults through the command line, as one table of cases:
//! each row damages a copy of a real session (or gives a bad argument),
//! runs one command and states the exact outcome: the exit code, words the
//! message must hold, and never a panic (101) or an abort (134).
//! The deeper cases (200 file variants, concurrent writers, full disks,
//! hostile DDS messages, bad checkpoints and manifests) have their own
//! tests beside this one.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_recorder::ros2msg::{CameraInfo, Image, JointState, SyncedSample};
use selfsense_recorder::session::{
    ChunkCompression, SessionReader, SessionWriter, WriterOptions, read_summary,
};
use selfsense_tests::fixtures::write_reference_session;
use selfsense_tests::{TestDir, selfsense};

/// How a row damages its copy of the session.
#[derive(Clone, Copy)]
enum Damage {
    /// Leave it as written.
    None,
    /// Flip a byte inside the first chunk's records.
    FlipInChunk,
    /// Add 2^44 to the first chunk's length field.
    ChunkLength,
    /// Replace the file with text.
    NotMcap,
    /// Empty the file.
    Empty,
    /// Cut the file in the middle of its first chunk.
    Truncate,
    /// Flip a bit of the magic bytes.
    Magic,
    /// Claim nearly 2^64 bytes for the first record inside the first chunk.
    InnerLength,
    /// Claim 2 TiB as the first (zstd) chunk's uncompressed size.
    ZstdSize,
    /// Rewrite every `camera_info` with this image size.
    CameraSize(u32, u32),
    /// Point the footer's summary offset past the end of the file.
    SummaryPastEnd,
    /// Flip four bytes of the summary section.
    SummaryFlips,
}

/// What a row does to the session's label sidecar before its command
/// (after `label --auto` has made one, for all but `None`).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Sidecar {
    /// No sidecar.
    None,
    /// The automatic labels, as saved.
    Labelled,
    /// Half a line appended: a save that was killed.
    Torn,
    /// A line of garbage inserted before the last change.
    Garbage,
    /// The header names another session.
    Foreign,
}

struct Case {
    name: &'static str,
    damage: Damage,
    sidecar: Sidecar,
    /// The command's arguments; `S` is the session, `OUT` a fresh path.
    args: &'static [&'static str],
    code: i32,
    /// Each must appear in stdout or stderr.
    says: &'static [&'static str],
}

const CASES: &[Case] = &[
    Case {
        name: "info names a flipped byte's damage",
        damage: Damage::FlipInChunk,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "CRC", "selfsense recover"],
    },
    Case {
        name: "label --auto refuses damaged data",
        damage: Damage::FlipInChunk,
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged", "selfsense recover"],
    },
    Case {
        name: "recover leaves the damaged chunk out and says so",
        damage: Damage::FlipInChunk,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "info survives a chunk length that lies, without allocating it",
        damage: Damage::ChunkLength,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "more than a chunk may hold"],
    },
    Case {
        name: "label --auto refuses a chunk length that lies",
        damage: Damage::ChunkLength,
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged"],
    },
    Case {
        name: "recover repairs a chunk length that lies from the chunk's header",
        damage: Damage::ChunkLength,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 0,
        says: &["verified"],
    },
    Case {
        name: "recover keeps a cut file's whole records",
        damage: Damage::Truncate,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 3,
        says: &["ends inside a chunk"],
    },
    Case {
        name: "label --auto on a cut file says where it ends and what to do",
        damage: Damage::Truncate,
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["selfsense recover"],
    },
    Case {
        name: "info reads a file whose footer points past its end, as unfinished",
        damage: Damage::SummaryPastEnd,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["NOT FINISHED", "selfsense recover"],
    },
    Case {
        name: "recover rebuilds a file whose footer points past its end",
        damage: Damage::SummaryPastEnd,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 0,
        says: &["verified", "nothing was lost"],
    },
    Case {
        name: "info reads a file with a damaged summary",
        damage: Damage::SummaryFlips,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["messages"],
    },
    Case {
        name: "recover refuses a file that is not MCAP and writes nothing",
        damage: Damage::NotMcap,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 1,
        says: &["not an MCAP file", "nothing was written"],
    },
    Case {
        name: "info refuses a file whose magic is wrong",
        damage: Damage::Magic,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 1,
        says: &["magic"],
    },
    Case {
        name: "info survives a record inside a chunk claiming nearly 2^64 bytes",
        damage: Damage::InnerLength,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED"],
    },
    Case {
        name: "recover leaves out a chunk whose records claim nearly 2^64 bytes",
        damage: Damage::InnerLength,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "info survives a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        sidecar: Sidecar::None,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "more than a chunk may hold"],
    },
    Case {
        name: "recover leaves out a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "label --auto refuses a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged"],
    },
    Case {
        name: "bench refuses negative seconds",
        damage: Damage::None,
        sidecar: Sidecar::None,
        args: &["bench", "sim", "--seconds=-1"],
        code: 2,
        says: &["--seconds"],
    },
    Case {
        name: "label --import refuses a NaN confidence and saves nothing",
        damage: Damage::None,
        sidecar: Sidecar::None,
        args: &["label", "S", "--import", "NAN_CSV"],
        code: 1,
        says: &["confidence NaN"],
    },
    Case {
        name: "recover refuses an empty file",
        damage: Damage::Empty,
        sidecar: Sidecar::None,
        args: &["recover", "S", "-o", "OUT"],
        code: 1,
        says: &["not an MCAP file"],
    },
    Case {
        name: "record refuses an absurd duration",
        damage: Damage::None,
        sidecar: Sidecar::None,
        args: &[
            "record",
            "--source",
            "sim",
            "--duration",
            "1e300",
            "-o",
            "OUT",
        ],
        code: 2,
        says: &["--duration"],
    },
    Case {
        name: "infer refuses an absurd duration",
        damage: Damage::None,
        sidecar: Sidecar::None,
        args: &[
            "infer",
            "--model",
            "OUT",
            "--source",
            "sim",
            "--duration",
            "1e300",
        ],
        code: 2,
        says: &["--duration"],
    },
    Case {
        name: "export onto the label sidecar itself is refused",
        damage: Damage::None,
        sidecar: Sidecar::Labelled,
        args: &["label", "S", "--export", "S.labels.ndjson"],
        code: 1,
        says: &["sidecar"],
    },
    Case {
        name: "a torn last sidecar line is ignored when reading",
        damage: Damage::None,
        sidecar: Sidecar::Torn,
        args: &["label", "S", "--export", "OUT.csv"],
        code: 0,
        says: &["exported"],
    },
    Case {
        name: "a garbage sidecar line names its line and changes nothing",
        damage: Damage::None,
        sidecar: Sidecar::Garbage,
        args: &["label", "S", "--export", "OUT.csv"],
        code: 1,
        says: &["line 3", "nothing was changed"],
    },
    Case {
        name: "another session's sidecar is refused and left alone",
        damage: Damage::None,
        sidecar: Sidecar::Foreign,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["belongs to session", "not changed"],
    },
    Case {
        name: "label --auto refuses a camera_info of width 0 without allocating",
        damage: Damage::CameraSize(0, 720),
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["camera model cannot be used", "width 0"],
    },
    Case {
        name: "label --auto refuses a 1×100000 camera_info",
        damage: Damage::CameraSize(1, 100_000),
        sidecar: Sidecar::None,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["camera model cannot be used"],
    },
];

/// Writes `from` again into `to` with every `camera_info`'s image size set to
/// `width × height` (the rest of each message as it was).
fn with_camera_size(from: &Path, to: &Path, width: u32, height: u32) {
    let mut reader = SessionReader::open(from).unwrap();
    let description = reader.require_description().unwrap().clone();
    let mut writer = SessionWriter::create(to, &description, &WriterOptions::default()).unwrap();
    for message in reader.by_ref() {
        let m = message.unwrap();
        let topic = m.channel.topic.clone();
        let log = m.log_time_nanos;
        if m.is::<CameraInfo>() {
            let mut info: CameraInfo = m.decode().unwrap();
            info.width = width;
            info.height = height;
            let _ = writer.write(&topic, &info, log).unwrap();
        } else if m.is::<Image>() {
            let _ = writer
                .write(&topic, &m.decode::<Image>().unwrap(), log)
                .unwrap();
        } else if m.is::<JointState>() {
            let _ = writer
                .write(&topic, &m.decode::<JointState>().unwrap(), log)
                .unwrap();
        } else if m.is::<SyncedSample>() {
            let _ = writer
                .write(&topic, &m.decode::<SyncedSample>().unwrap(), log)
                .unwrap();
        }
    }
    let _ = writer.finish().unwrap();
}

/// Applies `sidecar` to the sidecar of `session` (labelled first).
fn prepare_sidecar(session: &Path, sidecar: Sidecar) {
    if sidecar == Sidecar::None {
        return;
    }
    let _ = selfsense().arg("label").arg(session).arg("--auto").run_ok();
    let _ = selfsense()
        .arg("label")
        .arg(session)
        .args(["--auto", "--threshold", "0.001"])
        .run_ok();
    let path = PathBuf::from(format!("{}.labels.ndjson", session.display()));
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    match sidecar {
        Sidecar::None | Sidecar::Labelled => return,
        Sidecar::Torn => {
            let last = lines.last().unwrap().clone();
            lines.push(last[..last.len() / 2].to_owned());
            std::fs::write(&path, lines.join("\n")).unwrap();
            return;
        }
        Sidecar::Garbage => lines.insert(2, "{\"kind\": garbage".to_owned()),
        Sidecar::Foreign => {
            lines[0] = lines[0].replacen("session_id\":\"", "session_id\":\"0000", 1);
        }
    }
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
}

/// A fixture session of one compression, as bytes, with its chunks'
/// offsets and lengths.
struct Seed {
    bytes: Vec<u8>,
    chunks: Vec<(u64, u64)>,
}

fn seed(dir: &TestDir, compression: ChunkCompression) -> Seed {
    let path = dir.join(&format!("seed-{compression:?}.mcap"));
    let _ = write_reference_session(&path, compression);
    let chunks: Vec<(u64, u64)> = read_summary(&path)
        .unwrap()
        .unwrap()
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect();
    assert!(!chunks.is_empty(), "the fixture has no chunks");
    Seed {
        bytes: std::fs::read(&path).unwrap(),
        chunks,
    }
}

/// The framing (opcode, length) and fixed header of an uncompressed chunk:
/// its first record follows.
const CHUNK_HEAD: usize = 9 + 8 + 8 + 8 + 4 + 4 + 8;

fn damaged_copy(seed: &Seed, damage: Damage, path: &Path) {
    let mut bytes = seed.bytes.clone();
    let (start, len) = seed.chunks[0];
    match damage {
        Damage::None => {}
        Damage::FlipInChunk => bytes[(start + len - 30) as usize] ^= 0xff,
        Damage::ChunkLength => bytes[start as usize + 6] ^= 0x10,
        Damage::NotMcap => bytes = b"this is not a recording".to_vec(),
        Damage::Empty => bytes.clear(),
        Damage::Truncate => bytes.truncate((start + len / 2) as usize),
        Damage::Magic => bytes[1] ^= 0x01,
        Damage::InnerLength => {
            let at = start as usize + CHUNK_HEAD + 1;
            bytes[at..at + 8].copy_from_slice(&(u64::MAX - 15).to_le_bytes());
        }
        Damage::ZstdSize => {
            let at = start as usize + 9 + 16;
            bytes[at..at + 8].copy_from_slice(&(1u64 << 41).to_le_bytes());
        }
        Damage::SummaryPastEnd => {
            // The footer: opcode, length, summary start, summary offset
            // start, summary CRC; then the magic.
            let footer = bytes.len() - 8 - (1 + 8 + 8 + 8 + 4);
            let past = (bytes.len() as u64 + 1000).to_le_bytes();
            bytes[footer + 9..footer + 17].copy_from_slice(&past);
        }
        Damage::SummaryFlips => {
            let end = bytes.len() - 8 - (1 + 8 + 8 + 8 + 4);
            for k in 1..=4 {
                bytes[end - k * 97] ^= 0x5a;
            }
        }
        Damage::CameraSize(width, height) => {
            let original = path.with_extension("original.mcap");
            std::fs::write(&original, &bytes).unwrap();
            with_camera_size(&original, path, width, height);
            return;
        }
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn every_fault_case_has_its_exact_outcome() {
    let dir = TestDir::new();
    let plain = seed(&dir, ChunkCompression::None);
    let zstd = seed(&dir, ChunkCompression::Zstd);
    // A label import with a NaN confidence, on the fixture's first sample.
    let first_stamp = selfsense_labeler::ui::index::SampleIndex::build(&dir.join("seed-None.mcap"))
        .unwrap()
        .samples[0]
        .stamp_nanos;
    let nan_csv = dir.join("nan.csv");
    std::fs::write(
        &nan_csv,
        format!(
            "stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage\n{first_stamp},self,NaN,manual,,,\n"
        ),
    )
    .unwrap();
    let mut failures = Vec::new();
    for (i, case) in CASES.iter().enumerate() {
        let session = dir.join(&format!("case{i}.mcap"));
        let seed = if matches!(case.damage, Damage::ZstdSize) {
            &zstd
        } else {
            &plain
        };
        damaged_copy(seed, case.damage, &session);
        let out: PathBuf = dir.join(&format!("case{i}.out"));
        let sidecar = format!("{}.labels.ndjson", session.display());
        let args: Vec<String> = case
            .args
            .iter()
            .map(|a| match *a {
                "S" => session.display().to_string(),
                "OUT" => out.display().to_string(),
                "OUT.csv" => format!("{}.csv", out.display()),
                "S.labels.ndjson" => sidecar.clone(),
                "NAN_CSV" => nan_csv.display().to_string(),
                other => other.to_owned(),
            })
            .collect();
        prepare_sidecar(&session, case.sidecar);
        let sidecar_before = std::fs::read(&sidecar).ok();
        let result = selfsense().args(&args).run();
        let text = format!("{}\n{}", result.stdout, result.stderr);
        let mut problems = Vec::new();
        if result.code != Some(case.code) {
            problems.push(format!("exit {:?}, not {}", result.code, case.code));
        }
        if text.contains("panicked") {
            problems.push("a panic".to_owned());
        }
        for needle in case.says {
            if !text.contains(needle) {
                problems.push(format!("no {needle:?}"));
            }
        }
        if matches!(case.damage, Damage::NotMcap | Damage::Empty) && out.exists() {
            problems.push("an output was written".to_owned());
        }
        if matches!(case.sidecar, Sidecar::Garbage | Sidecar::Foreign)
            && std::fs::read(&sidecar).ok() != sidecar_before
        {
            problems.push("the refused sidecar was changed".to_owned());
        }
        if case.args.contains(&"--import") && Path::new(&sidecar).exists() {
            let saved = std::fs::read_to_string(&sidecar).unwrap();
            if saved.contains("NaN") || saved.contains("null") {
                problems.push("the refused import reached the sidecar".to_owned());
            }
        }
        if !problems.is_empty() {
            failures.push(format!("{}: {}\n{text}", case.name, problems.join(", ")));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// MCAP's opcode of an Attachment Index record.
const ATTACHMENT_INDEX: u8 = 0x0a;

/// The sample table's index in the summary claiming 2 TiB (the summary's
/// CRC cleared, so the summary itself still reads): reading the table is
/// an error naming the damage, not a 2 TiB allocation.
#[test]
fn a_sample_table_index_claiming_terabytes_is_an_error() {
    let dir = TestDir::new();
    let path = dir.join("s.mcap");
    let _ = write_reference_session(&path, ChunkCompression::None);
    let summary = read_summary(&path).unwrap().unwrap();
    let index = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == selfsense_recorder::session::samples::SAMPLE_TABLE)
        .expect("the fixture has a sample table");
    let mut bytes = std::fs::read(&path).unwrap();
    // The index record: its opcode, its length, then the attachment's
    // offset and length.
    let at = bytes
        .windows(17)
        .position(|w| w[0] == ATTACHMENT_INDEX && w[9..17] == index.offset.to_le_bytes())
        .expect("the attachment index is in the summary");
    bytes[at + 17..at + 25].copy_from_slice(&(1u64 << 41).to_le_bytes());
    // The footer's summary CRC (the last field before the 8 magic bytes):
    // 0 is "not computed".
    let crc = bytes.len() - 8 - 4;
    bytes[crc..crc + 4].fill(0);
    std::fs::write(&path, &bytes).unwrap();
    let error = selfsense_recorder::session::samples::read_sample_table(&path)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("sample table") && error.contains("past the file"),
        "{error}"
    );
}
