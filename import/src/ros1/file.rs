//! The framing of a ROS 1 bag (format 2.0), read and checked here before the
//! `rosbag` crate is trusted with any offset: the bag header, and each
//! chunk record's header.
//!
//! A record is a `uint32` header length, the header (fields, each a
//! `uint32` length then `name=value`), a `uint32` data length, the data.

use std::fs::File;
use std::os::unix::fs::FileExt;

/// What a ROS 1 bag of the supported format starts with.
pub(crate) const MAGIC: &[u8; 13] = b"#ROSBAG V2.0\n";
/// What every ROS 1 bag starts with, whatever its format version.
pub(crate) const ANY_VERSION_PREFIX: &[u8] = b"#ROSBAG V";

/// Longest record header accepted (connection headers hold whole message
/// definitions, a few kilobytes; this leaves plenty of room).
const MAX_HEADER_BYTES: u32 = 16 << 20;
/// Largest chunk accepted, compressed or not.
pub(crate) const MAX_CHUNK_BYTES: u64 = 1 << 30;

const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;

/// How to repair a bag that was not closed or was cut short.
pub(crate) const REINDEX_ADVICE: &str = "run `rosbag reindex FILE` (ROS 1; it keeps the original as FILE.orig.bag), then import the reindexed bag";

/// The bag header record's fields, and where the chunk section starts.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BagHeader {
    /// Offset of the index section (the end of the chunk section).
    pub(crate) index_pos: u64,
    /// Connections the index section lists.
    pub(crate) conn_count: u32,
    /// Chunks the index section lists.
    pub(crate) chunk_count: u32,
    /// Offset just after the bag header record.
    pub(crate) data_start: u64,
}

/// A chunk record whose framing was checked.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChunkFrame {
    /// Offset just after the record.
    pub(crate) end: u64,
}

fn read_at(file: &File, at: u64, buf: &mut [u8]) -> Result<(), String> {
    file.read_exact_at(buf, at)
        .map_err(|e| format!("cannot read {} bytes at offset {at}: {e}", buf.len()))
}

fn u32_at(file: &File, at: u64) -> Result<u32, String> {
    let mut bytes = [0; 4];
    read_at(file, at, &mut bytes)?;
    Ok(u32::from_le_bytes(bytes))
}

/// The `name=value` fields of a record header.
pub(crate) fn header_fields(mut header: &[u8]) -> Result<Vec<(&str, &[u8])>, String> {
    let mut fields = Vec::new();
    while !header.is_empty() {
        let Some((len, rest)) = header.split_first_chunk::<4>() else {
            return Err("record header ends inside a field length".into());
        };
        let len = u32::from_le_bytes(*len) as usize;
        if len > rest.len() {
            return Err(format!(
                "record header field of {len} bytes runs past the header's {}",
                rest.len()
            ));
        }
        let (field, rest) = rest.split_at(len);
        let Some(eq) = field.iter().position(|&b| b == b'=') else {
            return Err("record header field without `=`".into());
        };
        let name = std::str::from_utf8(&field[..eq])
            .map_err(|_| "record header field name is not text".to_owned())?;
        fields.push((name, &field[eq + 1..]));
        header = rest;
    }
    Ok(fields)
}

fn field<'a>(fields: &[(&str, &'a [u8])], name: &str) -> Option<&'a [u8]> {
    fields.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
}

fn u32_field(fields: &[(&str, &[u8])], name: &str) -> Result<u32, String> {
    let value = field(fields, name).ok_or_else(|| format!("the record has no `{name}` field"))?;
    let bytes: [u8; 4] = value
        .try_into()
        .map_err(|_| format!("`{name}` is {} bytes, not 4", value.len()))?;
    Ok(u32::from_le_bytes(bytes))
}

fn u64_field(fields: &[(&str, &[u8])], name: &str) -> Result<u64, String> {
    let value = field(fields, name).ok_or_else(|| format!("the record has no `{name}` field"))?;
    let bytes: [u8; 8] = value
        .try_into()
        .map_err(|_| format!("`{name}` is {} bytes, not 8", value.len()))?;
    Ok(u64::from_le_bytes(bytes))
}

fn op(fields: &[(&str, &[u8])]) -> Option<u8> {
    match field(fields, "op") {
        Some([op]) => Some(*op),
        _ => None,
    }
}

/// A record's header bytes at `at`, and the offset of its data length.
fn record_header(file: &File, at: u64, file_len: u64) -> Result<(Vec<u8>, u64), String> {
    if at + 4 > file_len {
        return Err(format!(
            "the file ends at offset {file_len}, inside a record at {at}"
        ));
    }
    let len = u32_at(file, at)?;
    if len > MAX_HEADER_BYTES || at + 4 + u64::from(len) + 4 > file_len {
        return Err(format!(
            "the record header at offset {at} claims {len} bytes, more than the file holds"
        ));
    }
    let mut header = vec![0; len as usize];
    read_at(file, at + 4, &mut header)?;
    Ok((header, at + 4 + u64::from(len)))
}

/// Reads and checks the bag header of `file` (`file_len` bytes long).
///
/// A bag that was never closed has `index_pos` 0; one cut short has an
/// `index_pos` past its end: both are refused with [`REINDEX_ADVICE`].
pub(crate) fn read_bag_header(file: &File, file_len: u64) -> Result<BagHeader, String> {
    let mut magic = [0; MAGIC.len()];
    if file_len < MAGIC.len() as u64 {
        return Err("not a ROS 1 bag: the file is shorter than the `#ROSBAG V2.0` line".into());
    }
    read_at(file, 0, &mut magic)?;
    if &magic != MAGIC {
        if magic.starts_with(ANY_VERSION_PREFIX) {
            let line = String::from_utf8_lossy(&magic);
            return Err(format!(
                "a ROS 1 bag of format `{}`; only format 2.0 is read: rewrite it with ROS 1's `rosbag filter FILE NEW.bag True`, then import NEW.bag",
                line.trim()
            ));
        }
        return Err("not a ROS 1 bag: it does not start with `#ROSBAG V2.0`".into());
    }
    let at = MAGIC.len() as u64;
    let (header, data_len_at) = record_header(file, at, file_len)
        .map_err(|e| format!("the bag header is damaged ({e}); {REINDEX_ADVICE}"))?;
    let fields = header_fields(&header)
        .map_err(|e| format!("the bag header is damaged ({e}); {REINDEX_ADVICE}"))?;
    if op(&fields) != Some(OP_BAG_HEADER) {
        return Err(format!(
            "the first record is not a bag header; {REINDEX_ADVICE}"
        ));
    }
    let damaged = |e: String| format!("the bag header is damaged ({e}); {REINDEX_ADVICE}");
    let index_pos = u64_field(&fields, "index_pos").map_err(damaged)?;
    let conn_count = u32_field(&fields, "conn_count").map_err(damaged)?;
    let chunk_count = u32_field(&fields, "chunk_count").map_err(damaged)?;
    let data_len = u32_at(file, data_len_at)?;
    let data_start = data_len_at + 4 + u64::from(data_len);
    if data_start > file_len {
        return Err(format!(
            "the file ends inside its bag header: the bag is truncated; {REINDEX_ADVICE}"
        ));
    }
    if index_pos == 0 {
        return Err(format!(
            "the bag was not closed (its header points at no index: the recording was cut off); {REINDEX_ADVICE}"
        ));
    }
    if index_pos < data_start || index_pos > file_len {
        return Err(format!(
            "the bag is truncated (its index should start at offset {index_pos}, the file is {file_len} bytes); {REINDEX_ADVICE}"
        ));
    }
    Ok(BagHeader {
        index_pos,
        conn_count,
        chunk_count,
        data_start,
    })
}

/// Checks the chunk record at `at` lies within `[data_start, index_pos)` and
/// is of a size the `rosbag` crate may decompress.
pub(crate) fn chunk_frame(file: &File, at: u64, header: &BagHeader) -> Result<ChunkFrame, String> {
    if at < header.data_start || at >= header.index_pos {
        return Err(format!(
            "the index lists a chunk at offset {at}, outside the chunk section ({}…{})",
            header.data_start, header.index_pos
        ));
    }
    let (record, data_len_at) = record_header(file, at, header.index_pos)?;
    let fields = header_fields(&record)?;
    if op(&fields) != Some(OP_CHUNK) {
        return Err(format!("the record at offset {at} is not a chunk"));
    }
    let size = u64::from(u32_field(&fields, "size")?);
    let compression = field(&fields, "compression")
        .ok_or_else(|| format!("the chunk at offset {at} has no `compression` field"))?;
    let data_len = u64::from(u32_at(file, data_len_at)?);
    let end = data_len_at + 4 + data_len;
    if end > header.index_pos {
        return Err(format!(
            "the chunk at offset {at} ({data_len} bytes) runs past the chunk section"
        ));
    }
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "the chunk at offset {at} claims {size} bytes uncompressed, more than the {MAX_CHUNK_BYTES} accepted"
        ));
    }
    match compression {
        b"none" if size != data_len => Err(format!(
            "the uncompressed chunk at offset {at} holds {data_len} bytes but claims {size}"
        )),
        b"none" | b"bz2" | b"lz4" => Ok(ChunkFrame { end }),
        other => Err(format!(
            "the chunk at offset {at} is compressed with `{}`, which ROS 1 bags do not use (none, bz2 and lz4 are read)",
            String::from_utf8_lossy(other)
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_bytes(name: &str, value: &[u8]) -> Vec<u8> {
        let mut out = ((name.len() + 1 + value.len()) as u32)
            .to_le_bytes()
            .to_vec();
        out.extend_from_slice(name.as_bytes());
        out.push(b'=');
        out.extend_from_slice(value);
        out
    }

    fn bag_start(index_pos: u64) -> Vec<u8> {
        let mut header = field_bytes("op", &[OP_BAG_HEADER]);
        header.extend(field_bytes("index_pos", &index_pos.to_le_bytes()));
        header.extend(field_bytes("conn_count", &0u32.to_le_bytes()));
        header.extend(field_bytes("chunk_count", &0u32.to_le_bytes()));
        let mut out = MAGIC.to_vec();
        out.extend((header.len() as u32).to_le_bytes());
        out.extend(header);
        out.extend(8u32.to_le_bytes());
        out.extend([b' '; 8]);
        out
    }

    fn temp_with(bytes: &[u8]) -> (tempfile::NamedTempFile, File, u64) {
        let tmp = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(tmp.path(), bytes).unwrap();
        let file = File::open(tmp.path()).unwrap();
        (tmp, file, bytes.len() as u64)
    }

    #[test]
    fn an_empty_closed_bag_has_its_index_at_the_end() {
        let mut bytes = bag_start(0);
        let len = bytes.len() as u64;
        bytes = bag_start(len);
        let (_tmp, file, file_len) = temp_with(&bytes);
        let header = read_bag_header(&file, file_len).unwrap();
        assert_eq!(header.index_pos, file_len);
        assert_eq!(header.data_start, file_len);
    }

    #[test]
    fn unclosed_and_truncated_bags_are_refused_with_advice() {
        let (_tmp, file, len) = temp_with(&bag_start(0));
        let err = read_bag_header(&file, len).unwrap_err();
        assert!(
            err.contains("not closed") && err.contains("rosbag reindex"),
            "{err}"
        );

        let (_tmp, file, len) = temp_with(&bag_start(1 << 40));
        let err = read_bag_header(&file, len).unwrap_err();
        assert!(
            err.contains("truncated") && err.contains("rosbag reindex"),
            "{err}"
        );

        let bytes = bag_start(100);
        for cut in [5, 14, 20, 40, bytes.len() - 3] {
            let (_tmp, file, len) = temp_with(&bytes[..cut]);
            assert!(
                read_bag_header(&file, len).is_err(),
                "cut at {cut} accepted"
            );
        }
    }

    #[test]
    fn other_files_and_versions_are_named() {
        let (_tmp, file, len) = temp_with(b"#ROSBAG V1.2\nrest of an old bag");
        let err = read_bag_header(&file, len).unwrap_err();
        assert!(err.contains("V1.2"), "{err}");
        let (_tmp, file, len) = temp_with(b"\x89PNG\r\n\x1a\n and then some bytes");
        let err = read_bag_header(&file, len).unwrap_err();
        assert!(err.starts_with("not a ROS 1 bag"), "{err}");
    }

    #[test]
    fn header_fields_reject_overlong_lengths() {
        let mut bytes = field_bytes("op", &[3]);
        bytes.extend(100u32.to_le_bytes());
        bytes.extend(b"x=1");
        assert!(header_fields(&bytes).is_err());
        assert!(header_fields(&[1, 0]).is_err());
        assert!(header_fields(&field_bytes("", b"")[..4]).is_err());
    }
}
