//! Import and export of labels as CSV and NDJSON.
//!
//! CSV columns: `stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage`
//! (empty cells for unknown modalities). NDJSON: one [`Label`] object per line.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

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

/// Writes `labels` to `path` (atomically: a temporary file renamed into place).
pub fn export(labels: &[Label], path: &Path) -> Result<()> {
    let format = Format::from_path(path)?;
    let tmp = path.with_extension("partial");
    let file =
        std::fs::File::create(&tmp).map_err(|e| Error::io("creating the export", &tmp, e))?;
    let mut out = BufWriter::new(file);
    let write = |out: &mut BufWriter<std::fs::File>, line: String| {
        out.write_all(line.as_bytes())
            .map_err(|e| Error::io("writing the export", &tmp, e))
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
        .map_err(|e| Error::io("writing the export", &tmp, e.into_error()))?;
    file.sync_all()
        .map_err(|e| Error::io("writing the export", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io("moving the export into place", path, e))
}

/// Reads labels from `path`; every label becomes [`Provenance::Imported`].
pub fn import(path: &Path) -> Result<Vec<Label>> {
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
}
