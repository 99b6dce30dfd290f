//! The sample table: every synchronised sample of a file with what a reader
//! needs before it reads any image — the image's stamp and log time, the
//! paired joint state's values, the ground truth — written by the
//! [`SessionWriter`](super::SessionWriter) as the attachment
//! [`SAMPLE_TABLE`] when the file is finished, so the review window opens a
//! long recording from its summary without reading (or decompressing) the
//! data. Files without it (recovered ones) are read the long way.
//!
//! Layout (little-endian): magic `SSSAMPL1`; the image topic and the joint
//! names (u32 length + UTF-8 each, the names preceded by their count); the
//! camera-info CDR payload of the image topic (u32 length, 0 when none);
//! the row count (u64); then per row: stamp (u64), image log time (u64),
//! skew (i64), truth (u8: 0 environment, 1 self, 2 unknown), then
//! position, velocity and effort for each joint (f32).

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use crate::error::{Error, Result};
use crate::ros2msg::{CameraInfo, CompressedImage, Image, RosMessage};

/// Name of the attachment.
pub const SAMPLE_TABLE: &str = "selfsense/samples";
const MAGIC: &[u8; 8] = b"SSSAMPL1";

/// One synchronised sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRow {
    /// Header stamp of its image.
    pub stamp_nanos: u64,
    /// Its image's log time.
    pub image_log_time: u64,
    /// Image-to-joint-state skew, nanoseconds.
    pub skew_nanos: i64,
    /// Ground truth, when the simulator published it.
    pub truth: Option<bool>,
    /// Position, velocity, effort per joint of [`SampleTable::joint_names`]
    /// (`3 × joints` values, 0 where not recorded).
    pub values: Vec<f32>,
}

/// The synchronised samples of one file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SampleTable {
    /// The image topic the samples pair.
    pub image_topic: String,
    /// Joint names, the order of each row's values.
    pub joint_names: Vec<String>,
    /// The image topic's camera model, when recorded.
    pub camera_info: Option<CameraInfo>,
    /// The samples, in the order they were written.
    pub rows: Vec<SampleRow>,
}

impl SampleTable {
    /// Values of row `i` for one quantity (0 position, 1 velocity, 2 effort).
    #[must_use]
    pub fn quantity(&self, i: usize, quantity: usize) -> &[f32] {
        let n = self.joint_names.len();
        &self.rows[i].values[quantity * n..(quantity + 1) * n]
    }

    fn encode(&self, camera_info: Option<&[u8]>) -> Vec<u8> {
        let n = self.joint_names.len();
        let mut out = Vec::with_capacity(64 + self.rows.len() * (25 + 12 * n));
        out.extend_from_slice(MAGIC);
        put_str(&mut out, &self.image_topic);
        out.extend_from_slice(&(n as u32).to_le_bytes());
        for name in &self.joint_names {
            put_str(&mut out, name);
        }
        let info = camera_info.unwrap_or_default();
        out.extend_from_slice(&(info.len() as u32).to_le_bytes());
        out.extend_from_slice(info);
        out.extend_from_slice(&(self.rows.len() as u64).to_le_bytes());
        for row in &self.rows {
            out.extend_from_slice(&row.stamp_nanos.to_le_bytes());
            out.extend_from_slice(&row.image_log_time.to_le_bytes());
            out.extend_from_slice(&row.skew_nanos.to_le_bytes());
            out.push(match row.truth {
                Some(false) => 0,
                Some(true) => 1,
                None => 2,
            });
            for v in &row.values {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    fn decode(bytes: &[u8]) -> std::result::Result<Self, String> {
        let mut r = Cursor { bytes, at: 0 };
        if r.take(8)? != MAGIC {
            return Err("not a sample table (unknown version)".to_owned());
        }
        let image_topic = r.string()?;
        let n = r.u32()? as usize;
        let joint_names = (0..n).map(|_| r.string()).collect::<Result<Vec<_>, _>>()?;
        let info_len = r.u32()? as usize;
        let info = r.take(info_len)?;
        let camera_info = if info.is_empty() {
            None
        } else {
            Some(CameraInfo::from_cdr(info).map_err(|e| e.to_string())?)
        };
        let rows = r.u64()? as usize;
        let row_len = 25 + 12 * n;
        if bytes.len().saturating_sub(r.at) != rows.saturating_mul(row_len) {
            return Err(format!("{rows} rows do not fill the table"));
        }
        let rows = (0..rows)
            .map(|_| {
                Ok(SampleRow {
                    stamp_nanos: r.u64()?,
                    image_log_time: r.u64()?,
                    skew_nanos: r.u64()? as i64,
                    truth: match r.take(1)?[0] {
                        0 => Some(false),
                        1 => Some(true),
                        _ => None,
                    },
                    values: (0..3 * n)
                        .map(|_| r.u32().map(f32::from_bits))
                        .collect::<Result<Vec<_>, _>>()?,
                })
            })
            .collect::<std::result::Result<Vec<_>, String>>()?;
        Ok(Self {
            image_topic,
            joint_names,
            camera_info,
            rows,
        })
    }
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| "the sample table is cut short".to_owned())?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn u32(&mut self) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().unwrap_or_default(),
        ))
    }

    fn u64(&mut self) -> std::result::Result<u64, String> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().unwrap_or_default(),
        ))
    }

    fn string(&mut self) -> std::result::Result<String, String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.take(n)?.to_vec()).map_err(|e| e.to_string())
    }
}

/// What the writer keeps to build the table as messages go by: the sample
/// join ([`super::join`]) fed each message as it is written, so the table
/// holds exactly the samples a streaming pass over the file joins.
#[derive(Default)]
pub(crate) struct SampleTableBuilder {
    join: super::join::Joiner,
    table: SampleTable,
}

impl SampleTableBuilder {
    /// Takes note of a message being written (payloads that do not decode
    /// are left out of the table; the message itself is still written).
    /// Images are not kept: the table has no payloads.
    pub(crate) fn observe(
        &mut self,
        type_name: &str,
        topic: &str,
        sequence: u32,
        log_time_nanos: u64,
        payload: &[u8],
    ) {
        if type_name == Image::TYPE_NAME || type_name == CompressedImage::TYPE_NAME {
            return;
        }
        let message = super::join::Message {
            schema_name: type_name,
            topic,
            sequence,
            log_time_nanos,
            payload,
        };
        if let Ok(Some(sample)) = self.join.push(&message) {
            self.add(&sample);
        }
    }

    fn add(&mut self, sample: &super::join::JoinedSample) {
        let state = &sample.joints;
        if self.table.rows.is_empty() {
            if let Some(topic) = self.join.image_topic() {
                topic.clone_into(&mut self.table.image_topic);
            }
            self.table.joint_names.clone_from(&state.name);
        }
        let n = self.table.joint_names.len();
        let mut values = vec![0f32; 3 * n];
        for (column, name) in self.table.joint_names.iter().enumerate() {
            if let Some(k) = state.index_of(name) {
                for (q, series) in [&state.position, &state.velocity, &state.effort]
                    .into_iter()
                    .enumerate()
                {
                    values[q * n + column] = series.get(k).copied().unwrap_or(0.0) as f32;
                }
            }
        }
        self.table.rows.push(SampleRow {
            stamp_nanos: sample.stamp_nanos,
            image_log_time: sample.image_log_time,
            skew_nanos: sample.skew_nanos,
            truth: sample.truth,
            values,
        });
    }

    /// The encoded table; `None` when the file has no samples.
    pub(crate) fn finish(mut self) -> Option<Vec<u8>> {
        if let Some(last) = self.join.finish() {
            self.add(&last);
        }
        if self.table.rows.is_empty() {
            return None;
        }
        let info_topic = crate::topics::camera_info_topic(&self.table.image_topic);
        let info = self.join.first_camera_payload(&info_topic);
        Some(self.table.encode(info))
    }
}

/// Reads the sample table of `path` through its summary. `Ok(None)` when
/// the file has no summary or no table (e.g. it was recovered); an error
/// when the table is there but damaged.
pub fn read_sample_table(path: &Path) -> Result<Option<SampleTable>> {
    let Some(summary) = super::read_summary(path)? else {
        return Ok(None);
    };
    let Some(index) = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == SAMPLE_TABLE)
    else {
        return Ok(None);
    };
    let mut file = File::open(path).map_err(|e| Error::io("opening the session file", path, e))?;
    let file_len = file
        .metadata()
        .map_err(|e| Error::io("reading the session file's size", path, e))?
        .len();
    // The index's offset and length come from the file: check them against
    // its size before allocating.
    if index.length > super::MAX_RECORD_BYTES
        || index
            .offset
            .checked_add(index.length)
            .is_none_or(|end| end > file_len)
    {
        return Err(Error::Damaged {
            problem: format!(
                "the sample table's index says {} bytes at byte {}, past the file's {file_len}",
                index.length, index.offset
            ),
            offset: index.offset,
            path: path.to_owned(),
        });
    }
    let mut record = vec![0u8; index.length as usize];
    file.seek(SeekFrom::Start(index.offset))
        .and_then(|_| file.read_exact(&mut record))
        .map_err(|e| Error::io("reading the sample table", path, e))?;
    let damaged = |problem: String| {
        Error::InvalidArgument(format!(
            "the sample table of {} is damaged ({problem}); `selfsense recover {} -o FIXED.mcap` rewrites the file without it",
            path.display(),
            path.display()
        ))
    };
    if record.len() < 9 {
        return Err(damaged("too short".to_owned()));
    }
    let parsed = mcap::parse_record(record[0], &record[9..]).map_err(|e| damaged(e.to_string()))?;
    let mcap::records::Record::Attachment { data, .. } = parsed else {
        return Err(damaged("not an attachment".to_owned()));
    };
    SampleTable::decode(&data).map(Some).map_err(damaged)
}
