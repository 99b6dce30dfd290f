//! Bad input and faults through the command line, as one table of cases:
//! each row damages a copy of a real session (or gives a bad argument),
//! runs one command and states the exact outcome: the exit code, words the
//! message must hold, and never a panic (101) or an abort (134).
//! The deeper cases (200 file variants, concurrent writers, full disks,
//! hostile DDS messages, bad checkpoints and manifests) have their own
//! tests beside this one.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_recorder::session::{ChunkCompression, read_summary};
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
}

struct Case {
    name: &'static str,
    damage: Damage,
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
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "CRC", "selfsense recover"],
    },
    Case {
        name: "label --auto refuses damaged data",
        damage: Damage::FlipInChunk,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged", "selfsense recover"],
    },
    Case {
        name: "recover leaves the damaged chunk out and says so",
        damage: Damage::FlipInChunk,
        args: &["recover", "S", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "info survives a chunk length that lies, without allocating it",
        damage: Damage::ChunkLength,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "more than a chunk may hold"],
    },
    Case {
        name: "label --auto refuses a chunk length that lies",
        damage: Damage::ChunkLength,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged"],
    },
    Case {
        name: "recover repairs a chunk length that lies from the chunk's header",
        damage: Damage::ChunkLength,
        args: &["recover", "S", "OUT"],
        code: 0,
        says: &["verified"],
    },
    Case {
        name: "recover keeps a cut file's whole records",
        damage: Damage::Truncate,
        args: &["recover", "S", "OUT"],
        code: 3,
        says: &["ends inside a chunk"],
    },
    Case {
        name: "recover refuses a file that is not MCAP and writes nothing",
        damage: Damage::NotMcap,
        args: &["recover", "S", "OUT"],
        code: 1,
        says: &["not an MCAP file", "nothing was written"],
    },
    Case {
        name: "info refuses a file whose magic is wrong",
        damage: Damage::Magic,
        args: &["info", "S"],
        code: 1,
        says: &["magic"],
    },
    Case {
        name: "info survives a record inside a chunk claiming nearly 2^64 bytes",
        damage: Damage::InnerLength,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED"],
    },
    Case {
        name: "recover leaves out a chunk whose records claim nearly 2^64 bytes",
        damage: Damage::InnerLength,
        args: &["recover", "S", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "info survives a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        args: &["info", "S"],
        code: 0,
        says: &["DAMAGED", "more than a chunk may hold"],
    },
    Case {
        name: "recover leaves out a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        args: &["recover", "S", "OUT"],
        code: 3,
        says: &["damaged chunks were left out"],
    },
    Case {
        name: "label --auto refuses a zstd chunk claiming 2 TiB uncompressed",
        damage: Damage::ZstdSize,
        args: &["label", "S", "--auto"],
        code: 1,
        says: &["damaged"],
    },
    Case {
        name: "bench refuses negative seconds",
        damage: Damage::None,
        args: &["bench", "sim", "--seconds=-1"],
        code: 2,
        says: &["--seconds"],
    },
    Case {
        name: "label --import refuses a NaN confidence and saves nothing",
        damage: Damage::None,
        args: &["label", "S", "--import", "NAN_CSV"],
        code: 1,
        says: &["confidence NaN"],
    },
    Case {
        name: "recover refuses an empty file",
        damage: Damage::Empty,
        args: &["recover", "S", "OUT"],
        code: 1,
        says: &["not an MCAP file"],
    },
    Case {
        name: "record refuses an absurd duration",
        damage: Damage::None,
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
        args: &["label", "S", "--export", "S.labels.ndjson"],
        code: 1,
        says: &["sidecar"],
    },
];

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
                "S.labels.ndjson" => sidecar.clone(),
                "NAN_CSV" => nan_csv.display().to_string(),
                other => other.to_owned(),
            })
            .collect();
        if matches!(case.args.first(), Some(&"label")) && case.args.contains(&"--export") {
            let _ = selfsense()
                .arg("label")
                .arg(&session)
                .arg("--auto")
                .run_ok();
        }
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
