//! Import and export of labels as CSV and NDJSON.
//!
//! CSV columns: `stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage`
//! (empty cells for unknown modalities). NDJSON: one [`Label`] object per line.
//! Every imported label must pass [`Label::validate`]; [`import_for`] also
//! checks each stamp against the session's samples.

use std::collections::HashSet;
use std::hash::BuildHasher;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};
use crate::label::{Label, Provenance, Tag};

/// File formats for labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Comma-separated values with a header row.
    Csv,
    /// One JSON object per line.
    Ndjson,
}

impl Format {
    /// From the file extension (`.csv`, `.ndjson`, `.jsonl`).
    pub fn from_path(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => Ok(Self::Csv),
            Some("ndjson" | "jsonl") => Ok(Self::Ndjson),
            _ => Err(Error::InvalidArgument(format!(
                "cannot tell the format of {}: name it .csv or .ndjson",
                path.display()
            ))),
        }
    }
}

const CSV_HEADER: &str = "stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage";

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// Writes `labels` to `path` atomically: into a temporary file beside it,
/// synced, then renamed into place, so a failed export leaves whatever was
/// there before (and no partial file). Refuses to replace a label sidecar.
pub fn export(labels: &[Label], path: &Path) -> Result<()> {
    let format = Format::from_path(path)?;
    if is_label_sidecar(path) {
        return Err(Error::ExportOverSidecar {
            path: path.to_owned(),
        });
    }
    let tmp = temporary_beside(path)?;
    let written = write_export(labels, format, &tmp).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| Error::io("moving the export into place", path, e))
    });
    if written.is_err()
        && let Err(e) = std::fs::remove_file(&tmp)
        && e.kind() != std::io::ErrorKind::NotFound
    {
        tracing::warn!(
            "removing the unfinished export failed ({e}); delete it: {}",
            tmp.display()
        );
    }
    written
}

fn write_export(labels: &[Label], format: Format, tmp: &Path) -> Result<()> {
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(tmp)
        .map_err(|e| Error::io("creating the export", tmp, e))?;
    let mut out = BufWriter::new(file);
    let write = |out: &mut BufWriter<std::fs::File>, line: String| {
        out.write_all(line.as_bytes())
            .map_err(|e| Error::io("writing the export", tmp, e))
    };
    if format == Format::Csv {
        write(&mut out, format!("{CSV_HEADER}\n"))?;
    }
    for l in labels {
        let line = match format {
            Format::Csv => format!(
                "{},{},{:.4},{},{},{},{}\n",
                l.stamp_nanos,
                l.tag,
                l.confidence,
                l.provenance.as_str(),
                opt(l.image_self),
                opt(l.proprio_self),
                opt(l.coverage)
            ),
            Format::Ndjson => {
                let mut s =
                    serde_json::to_string(l).map_err(|e| Error::InvalidArgument(e.to_string()))?;
                s.push('\n');
                s
            }
        };
        write(&mut out, line)?;
    }
    let file = out
        .into_inner()
        .map_err(|e| Error::io("writing the export", tmp, e.into_error()))?;
    file.sync_all()
        .map_err(|e| Error::io("writing the export", tmp, e))
}

/// `.NAME.PID-N.partial` in the folder of `path`.
fn temporary_beside(path: &Path) -> Result<PathBuf> {
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let name = path.file_name().ok_or_else(|| {
        Error::InvalidArgument(format!(
            "the export needs a file name, not a folder: {}",
            path.display()
        ))
    })?;
    let mut tmp = std::ffi::OsString::from(".");
    tmp.push(name);
    tmp.push(format!(
        ".{}-{}.partial",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    Ok(path.with_file_name(tmp))
}

/// Whether `path` is a label sidecar: its first line is the store's header.
fn is_label_sidecar(path: &Path) -> bool {
    #[derive(serde::Deserialize)]
    struct Kind {
        kind: String,
    }
    let Ok(file) = std::fs::File::open(path) else {
        return false;
    };
    let mut first = Vec::new();
    if BufReader::new(file.take(4096))
        .read_until(b'\n', &mut first)
        .is_err()
    {
        return false;
    }
    serde_json::from_slice::<Kind>(first.trim_ascii_end()).is_ok_and(|k| k.kind == "header")
}

/// Reads labels from `path`; every label becomes [`Provenance::Imported`].
/// A label that fails [`Label::validate`] (a NaN or infinite confidence,
/// one outside 0.5…1, a coverage outside 0…1) is an error naming its line.
pub fn import(path: &Path) -> Result<Vec<Label>> {
    read_labels(path, |_| true)
}

/// As [`import`], for the session whose samples have the image stamps
/// `stamps`: a label for no sample of it is an error naming its line.
pub fn import_for<S: BuildHasher>(path: &Path, stamps: &HashSet<u64, S>) -> Result<Vec<Label>> {
    read_labels(path, |stamp| stamps.contains(&stamp))
}

fn read_labels(path: &Path, is_sample: impl Fn(u64) -> bool) -> Result<Vec<Label>> {
    let format = Format::from_path(path)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io("opening the import", path, e))?;
    let mut labels = Vec::new();
    let bad = |line: usize, problem: String| Error::BadImport {
        line,
        problem,
        path: path.to_owned(),
    };
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let number = i + 1;
        let line = line.map_err(|e| Error::io("reading the import", path, e))?;
        if line.trim().is_empty() || (format == Format::Csv && number == 1) {
            if format == Format::Csv && number == 1 && line.trim() != CSV_HEADER {
                return Err(bad(1, format!("the header must be `{CSV_HEADER}`")));
            }
            continue;
        }
        let mut label = match format {
            Format::Ndjson => {
                serde_json::from_str::<Label>(&line).map_err(|e| bad(number, e.to_string()))?
            }
            Format::Csv => parse_csv_row(&line).map_err(|p| bad(number, p))?,
        };
        label
            .validate()
            .map_err(|problem| bad(number, format!("{problem}; fix or remove that row")))?;
        if !is_sample(label.stamp_nanos) {
            return Err(bad(
                number,
                format!(
                    "stamp {} is the image stamp of no sample in this session; import labels exported from this session, or drop that row",
                    label.stamp_nanos
                ),
            ));
        }
        label.provenance = Provenance::Imported;
        labels.push(label);
    }
    Ok(labels)
}

fn parse_csv_row(line: &str) -> Result<Label, String> {
    let cells: Vec<&str> = line.split(',').map(str::trim).collect();
    if cells.len() != 7 {
        return Err(format!("expected 7 cells, found {}", cells.len()));
    }
    let flag = |s: &str| -> Result<Option<bool>, String> {
        match s {
            "" => Ok(None),
            "true" => Ok(Some(true)),
            "false" => Ok(Some(false)),
            other => Err(format!("{other:?} is not true, false or empty")),
        }
    };
    Ok(Label {
        stamp_nanos: cells[0]
            .parse()
            .map_err(|_| format!("stamp {:?} is not a number", cells[0]))?,
        tag: cells[1].parse::<Tag>()?,
        confidence: cells[2]
            .parse()
            .map_err(|_| format!("confidence {:?} is not a number", cells[2]))?,
        provenance: cells[3].parse()?,
        image_self: flag(cells[4])?,
        proprio_self: flag(cells[5])?,
        coverage: if cells[6].is_empty() {
            None
        } else {
            Some(
                cells[6]
                    .parse()
                    .map_err(|_| format!("coverage {:?} is not a number", cells[6]))?,
            )
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_and_ndjson_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let labels = vec![
            Label {
                stamp_nanos: 17,
                tag: Tag::SelfInView,
                confidence: 0.75,
                provenance: Provenance::AutoKinematics,
                image_self: Some(true),
                proprio_self: Some(false),
                coverage: Some(0.0125),
            },
            Label {
                stamp_nanos: 18,
                tag: Tag::Environment,
                confidence: 1.0,
                provenance: Provenance::Manual,
                image_self: None,
                proprio_self: None,
                coverage: None,
            },
        ];
        for name in ["l.csv", "l.ndjson"] {
            let path = dir.path().join(name);
            export(&labels, &path).unwrap();
            let back = import(&path).unwrap();
            assert_eq!(back.len(), 2);
            assert_eq!(back[0].tag, Tag::SelfInView);
            assert_eq!(back[0].coverage, Some(0.0125));
            assert_eq!(back[1].image_self, None);
            assert!(back.iter().all(|l| l.provenance == Provenance::Imported));
        }
    }

    #[test]
    fn bad_rows_name_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("l.csv");
        std::fs::write(
            &path,
            format!("{CSV_HEADER}\n1,self,0.9,manual,,,\n2,selfie,0.9,manual,,,\n"),
        )
        .unwrap();
        let err = import(&path).err().unwrap().to_string();
        assert!(err.contains("line 3") && err.contains("selfie"), "{err}");
        assert!(Format::from_path(Path::new("x.txt")).is_err());
    }

    #[test]
    fn non_finite_or_out_of_range_values_are_refused_with_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("l.csv");
        for (row, what) in [
            ("2,self,NaN,manual,,,", "confidence NaN"),
            ("2,self,inf,manual,,,", "confidence inf"),
            ("2,self,-inf,manual,,,", "confidence -inf"),
            ("2,self,0.3,manual,,,", "confidence 0.3"),
            ("2,self,1.5,manual,,,", "confidence 1.5"),
            ("2,self,0.9,manual,,,NaN", "coverage NaN"),
            ("2,self,0.9,manual,,,1.5", "coverage 1.5"),
        ] {
            std::fs::write(&csv, format!("{CSV_HEADER}\n1,self,0.9,manual,,,\n{row}\n")).unwrap();
            let err = import(&csv).err().unwrap().to_string();
            assert!(
                err.contains(what) && err.contains("(line 3)") && err.ends_with("l.csv"),
                "{row}: {err}"
            );
        }
        let ndjson = dir.path().join("l.ndjson");
        for (row, what) in [
            (
                r#"{"stamp_nanos":2,"tag":"self","confidence":0.2,"provenance":"manual"}"#,
                "confidence 0.2",
            ),
            (
                r#"{"stamp_nanos":2,"tag":"self","confidence":1e39,"provenance":"manual"}"#,
                "out of range",
            ),
            (
                r#"{"stamp_nanos":2,"tag":"self","confidence":null,"provenance":"manual"}"#,
                "null",
            ),
        ] {
            std::fs::write(&ndjson, format!("{row}\n")).unwrap();
            let err = import(&ndjson).err().unwrap().to_string();
            assert!(
                err.contains(what) && err.contains("(line 1)"),
                "{row}: {err}"
            );
        }
        std::fs::write(
            &csv,
            format!("{CSV_HEADER}\n1,self,0.5,manual,,,0\n2,environment,1,manual,,,1\n"),
        )
        .unwrap();
        assert_eq!(
            import(&csv).unwrap().len(),
            2,
            "both ends of the ranges are valid"
        );
    }

    #[test]
    fn stamps_of_no_sample_are_refused_with_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("l.csv");
        std::fs::write(
            &csv,
            format!("{CSV_HEADER}\n10,self,0.9,manual,,,\n20,self,0.9,manual,,,\n11,self,0.9,manual,,,\n"),
        )
        .unwrap();
        let stamps: HashSet<u64> = [10, 20, 30].into_iter().collect();
        let err = import_for(&csv, &stamps).err().unwrap().to_string();
        assert!(
            err.contains("stamp 11") && err.contains("(line 4)"),
            "{err}"
        );
        assert_eq!(
            import(&csv).unwrap().len(),
            3,
            "without a session any stamp goes"
        );
    }

    #[test]
    fn export_never_replaces_a_label_sidecar() {
        let dir = tempfile::tempdir().unwrap();
        let sidecar = dir.path().join("s.mcap.labels.ndjson");
        let journal = "{\"kind\":\"header\",\"format\":1,\"session_id\":\"abc\"}\n";
        std::fs::write(&sidecar, journal).unwrap();
        let err = export(&[], &sidecar).err().unwrap().to_string();
        assert!(
            err.contains("label sidecar") && err.ends_with("s.mcap.labels.ndjson"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&sidecar).unwrap(), journal);
        // An earlier export of plain labels is replaced as usual.
        let plain = dir.path().join("plain.ndjson");
        std::fs::write(&plain, "{\"stamp_nanos\":1}\n").unwrap();
        export(&[], &plain).unwrap();
        assert_eq!(std::fs::read_to_string(&plain).unwrap(), "");
    }

    #[test]
    fn a_failed_export_leaves_no_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        let label = Label {
            stamp_nanos: 1,
            tag: Tag::SelfInView,
            confidence: 0.9,
            provenance: Provenance::Manual,
            image_self: None,
            proprio_self: None,
            coverage: None,
        };
        // Renaming a file onto a folder fails after the whole export was written.
        let target = dir.path().join("taken.csv");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep"), "kept").unwrap();
        assert!(export(std::slice::from_ref(&label), &target).is_err());
        let names = |dir: &Path| -> Vec<String> {
            let mut names: Vec<String> = std::fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            names
        };
        assert_eq!(names(dir.path()), ["taken.csv"], "no partial file is left");
        assert_eq!(
            std::fs::read_to_string(target.join("keep")).unwrap(),
            "kept"
        );
        let good = dir.path().join("good.csv");
        export(&[label], &good).unwrap();
        assert_eq!(names(dir.path()), ["good.csv", "taken.csv"]);
    }
}
