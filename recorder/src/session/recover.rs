//! Rebuilding a valid session file from a damaged one (a recording that
//! was killed, cut short by a full disk, or changed on disk afterwards).
//!
//! The data section is walked one top-level record at a time, framed here
//! rather than by the MCAP library, so that one bad record costs only
//! itself: each chunk is read whole, its CRC checked, and its records
//! copied only when it is intact. A chunk that fails is left out and the
//! walk carries on at the next record, found from the chunk's own header
//! when its length field is wrong, or by scanning for the next plausible
//! record when nothing in it can be trusted. Lengths are checked against
//! the file's size and [`MAX_RECORD_BYTES`] before anything is allocated.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::McapError;
use mcap::records::{MessageHeader, Metadata, Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use crate::error::{Error, Result};
use crate::session::reader::{inner_lengths_fit, linear_options};
use crate::session::{FileFormat, MAX_RECORD_BYTES, SessionReader, read_layout, read_summary};
use crate::topics;

/// Opcode and length in front of every record.
const FRAMING: u64 = 1 + 8;

/// A chunk header's fixed part: start and end time, uncompressed size and
/// CRC, the compression string's length (the string follows, then the
/// compressed size).
const CHUNK_HEADER_FIXED: u64 = 8 + 8 + 8 + 4 + 4;

/// The most problems a report lists (the counts cover all of them).
const MAX_PROBLEMS: usize = 20;

/// What `recover` found and wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// Messages copied into the output.
    pub messages: u64,
    /// Channels found.
    pub channels: usize,
    /// Metadata records copied (the session description among them).
    pub metadata: usize,
    /// Whether the input reached its Data End record (it was closed properly).
    pub input_was_complete: bool,
    /// Damaged chunks left out (a CRC that does not match their records, a
    /// length that does not fit, records that do not parse).
    pub skipped_chunks: u64,
    /// Messages the skipped chunks held, by the message indexes the file
    /// keeps beside them (those whose indexes are gone too are not counted).
    pub lost_messages: u64,
    /// Bytes of the input that could not be used.
    pub lost_bytes: u64,
    /// Messages kept from a chunk torn off by the end of the file (a killed
    /// recorder): whole records, written before the cut, that no CRC covers.
    pub salvaged_messages: u64,
    /// Whether the file ends inside a chunk (a killed recorder or a full
    /// disk): the record being written at the cut is lost.
    pub torn_end: bool,
    /// What was found, in file order (the first few).
    pub problems: Vec<String>,
}

impl RecoverReport {
    /// Whether part of the input could not be used: what it held is lost.
    #[must_use]
    pub fn lost_data(&self) -> bool {
        self.torn_end || self.lost_bytes > 0 || self.skipped_chunks > 0 || self.lost_messages > 0
    }

    fn problem(&mut self, at: u64, what: impl std::fmt::Display) {
        if self.problems.len() < MAX_PROBLEMS {
            self.problems.push(format!("byte {at}: {what}"));
        }
    }
}

/// Copies every readable schema, channel, message and metadata record of
/// `broken` into a new, finished `out`, then reads `out` back to check it.
/// Nothing is written when `broken` is not an MCAP file (a ROS 1 bag is
/// pointed to `selfsense import`; see [`FileFormat::refusal`]).
pub fn recover(broken: &Path, out: &Path) -> Result<RecoverReport> {
    if broken == out {
        return Err(Error::InvalidArgument(
            "recover writes a new file: give an output path other than the input".to_owned(),
        ));
    }
    let mut input = Input::open(broken)?;
    // A ROS 1 bag, an sqlite3 bag or anything else is refused before the
    // output is created, by what its first bytes say it is.
    if let Some(why) = FileFormat::of_bytes(&input.read_at(0, 16)?).refusal() {
        return Err(Error::InvalidArgument(format!(
            "there is nothing to recover and nothing was written: {why}: {}",
            broken.display()
        )));
    }
    if input.len == mcap::MAGIC.len() as u64 {
        return Err(Error::InvalidArgument(format!(
            "the file holds nothing after MCAP's magic bytes (the recorder stopped before writing anything), so nothing was written: {}",
            broken.display()
        )));
    }
    // The summary, when it survived, names every channel (a fallback for a
    // channel whose record was in a damaged chunk) and every chunk's length.
    let summary = read_summary(broken).ok().flatten();
    let output = crate::session::create_new(out, "creating the recovered file")?;
    let writer = mcap::WriteOptions::new()
        .profile(topics::ROS2_PROFILE)
        .library(concat!("selfsense ", env!("CARGO_PKG_VERSION"), " recover"))
        .compression(None)
        .create(BufWriter::with_capacity(1 << 20, output))
        .map_err(|e| Error::mcap("starting the recovered file", out, e))?;
    let mut copy = Copy {
        writer,
        out,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        summary_channels: summary
            .as_ref()
            .map(|s| s.channels.clone())
            .unwrap_or_default(),
        report: RecoverReport {
            messages: 0,
            channels: 0,
            metadata: 0,
            input_was_complete: false,
            skipped_chunks: 0,
            lost_messages: 0,
            lost_bytes: 0,
            salvaged_messages: 0,
            torn_end: false,
            problems: Vec::new(),
        },
    };
    let summary_lengths: HashMap<u64, u64> = summary
        .as_ref()
        .map(|s| {
            s.chunk_indexes
                .iter()
                .map(|c| (c.chunk_start_offset, c.chunk_length))
                .collect()
        })
        .unwrap_or_default();
    walk(&mut input, &mut copy, &summary_lengths)?;

    let Copy {
        mut writer,
        channels,
        mut report,
        ..
    } = copy;
    report.channels = channels.len();
    writer
        .write_metadata(&Metadata {
            name: "selfsense.recovery".to_owned(),
            metadata: BTreeMap::from([
                ("source".to_owned(), broken.display().to_string()),
                ("messages".to_owned(), report.messages.to_string()),
                ("lost_data".to_owned(), report.lost_data().to_string()),
                (
                    "skipped_chunks".to_owned(),
                    report.skipped_chunks.to_string(),
                ),
                ("lost_messages".to_owned(), report.lost_messages.to_string()),
            ]),
        })
        .map_err(|e| Error::mcap("writing the recovered file", out, e))?;
    writer
        .finish()
        .map_err(|e| Error::mcap("finishing the recovered file", out, e))?;
    drop(writer);
    verify(out, report.messages)?;
    Ok(report)
}

/// Walks the data section record by record from just after the magic.
fn walk(input: &mut Input, copy: &mut Copy<'_>, summary_lengths: &HashMap<u64, u64>) -> Result<()> {
    let mut pos = mcap::MAGIC.len() as u64;
    // Set after a skipped chunk: the message indexes right behind it say
    // how many messages it held.
    let mut counting_lost = false;
    while pos < input.len {
        if pos + FRAMING > input.len {
            copy.report.lost_bytes += input.len - pos;
            copy.report
                .problem(pos, "the file ends inside a record's header");
            break;
        }
        let (opcode, declared) = input.framing_at(pos)?;
        if opcode == op::DATA_END || opcode == op::FOOTER {
            copy.report.input_was_complete = true;
            break;
        }
        if opcode == op::CHUNK {
            counting_lost = false;
            match chunk_extent(input, pos, declared, summary_lengths)? {
                Extent::Whole(len) => {
                    let mut bytes = input.read_at(pos, (FRAMING + len) as usize)?;
                    // A length field that lied is set right (the CRC covers
                    // the records, not the framing).
                    bytes[1..9].copy_from_slice(&len.to_le_bytes());
                    let (records, failure) = records_of(&bytes, true);
                    if let Some(e) = failure {
                        copy.report.skipped_chunks += 1;
                        copy.report.lost_bytes += FRAMING + len;
                        copy.report
                            .problem(pos, format!("damaged chunk left out ({e})"));
                        counting_lost = true;
                    } else {
                        for record in records {
                            copy.take(record, pos, false)?;
                        }
                    }
                    pos += FRAMING + len;
                }
                Extent::Torn => {
                    // A killed recorder: keep the whole records before the cut.
                    let bytes = input.read_at(pos, (input.len - pos) as usize)?;
                    let (records, _) = records_of(&bytes, false);
                    let before = copy.report.salvaged_messages;
                    for record in records {
                        copy.take(record, pos, true)?;
                    }
                    let kept = copy.report.salvaged_messages - before;
                    copy.report.torn_end = true;
                    copy.report.problem(
                        pos,
                        format!(
                            "the file ends inside a chunk; {kept} whole messages before the cut were kept"
                        ),
                    );
                    break;
                }
                Extent::Unknown => {
                    let next = resync(input, pos + 1)?;
                    copy.report.skipped_chunks += 1;
                    copy.report.lost_bytes += next - pos;
                    copy.report.problem(
                        pos,
                        format!(
                            "a chunk whose length cannot be trusted ({declared} bytes declared); {} bytes skipped to the next readable record",
                            next - pos
                        ),
                    );
                    counting_lost = true;
                    pos = next;
                }
            }
            continue;
        }
        // Any other record: its length must fit the file.
        let fits = declared <= MAX_RECORD_BYTES
            && pos
                .checked_add(FRAMING + declared)
                .is_some_and(|end| end <= input.len);
        if !fits {
            let next = resync(input, pos + 1)?;
            copy.report.lost_bytes += next - pos;
            copy.report.problem(
                pos,
                format!(
                    "a record (opcode {opcode:#04x}) declares {declared} bytes, past the file's end; {} bytes skipped",
                    next - pos
                ),
            );
            pos = next;
            continue;
        }
        let body = input.read_at(pos + FRAMING, declared as usize)?;
        let parsed = if inner_lengths_fit(opcode, &body) {
            mcap::parse_record(opcode, &body)
        } else {
            Err(McapError::UnexpectedEoc)
        };
        match parsed {
            Ok(Record::MessageIndex(index)) => {
                if counting_lost {
                    copy.report.lost_messages += index.records.len() as u64;
                }
            }
            Ok(record) => {
                counting_lost = false;
                copy.take(record.into_owned(), pos, false)?;
            }
            Err(e) => {
                counting_lost = false;
                copy.report.lost_bytes += FRAMING + declared;
                copy.report.problem(
                    pos,
                    format!("a record (opcode {opcode:#04x}) does not parse ({e})"),
                );
            }
        }
        pos += FRAMING + declared;
    }
    Ok(())
}

/// How far a chunk at `pos` reaches.
enum Extent {
    /// This many bytes after its framing.
    Whole(u64),
    /// Past the file's end: the file was cut inside it.
    Torn,
    /// Neither its length field nor its header can be trusted.
    Unknown,
}

/// Picks the chunk's length: the declared one, else the one its header
/// implies (header plus compressed size: writers do not pad), else the
/// summary's, the first that ends where a record (or the file) begins.
fn chunk_extent(
    input: &mut Input,
    pos: u64,
    declared: u64,
    summary_lengths: &HashMap<u64, u64>,
) -> Result<Extent> {
    let implied = input
        .chunk_header_at(pos)?
        .map(|(header_len, compressed)| header_len.saturating_add(compressed));
    let summary = summary_lengths
        .get(&pos)
        .and_then(|total| total.checked_sub(FRAMING));
    let mut past_end = false;
    for len in [Some(declared), implied, summary].into_iter().flatten() {
        if len > MAX_RECORD_BYTES {
            continue;
        }
        let Some(end) = pos.checked_add(FRAMING + len) else {
            continue;
        };
        if end > input.len {
            past_end = true;
            continue;
        }
        if input.record_starts_at(end)? {
            return Ok(Extent::Whole(len));
        }
    }
    // Cut by the end of the file when the header itself agrees with the
    // length field, so both say the chunk runs past the end.
    if past_end && implied == Some(declared) {
        return Ok(Extent::Torn);
    }
    Ok(Extent::Unknown)
}

/// The offset of the next record at or after `from` that looks whole: a
/// chunk whose header agrees with its length, or a schema, channel,
/// metadata or Data End record that parses. The file's end when none does.
fn resync(input: &mut Input, from: u64) -> Result<u64> {
    const WINDOW: u64 = 16 << 20;
    let mut start = from;
    while start < input.len {
        let window = input.read_at(start, (input.len - start).min(WINDOW) as usize)?;
        for (i, &opcode) in window.iter().enumerate() {
            if matches!(
                opcode,
                op::CHUNK | op::SCHEMA | op::CHANNEL | op::METADATA | op::DATA_END
            ) && input.whole_record_at(start + i as u64)?
            {
                return Ok(start + i as u64);
            }
        }
        start += window.len() as u64;
    }
    Ok(input.len)
}

/// The records inside one top-level record (`bytes`: its opcode, length
/// and body), read by the MCAP library: a chunk's CRC checked before any of
/// its records is given (`check_crc`), or, for a torn chunk, every whole
/// record before the cut. The error, if reading stopped on one.
fn records_of(bytes: &[u8], check_crc: bool) -> (Vec<Record<'static>>, Option<McapError>) {
    let options = linear_options()
        .with_skip_start_magic(true)
        .with_prevalidate_chunk_crcs(check_crc);
    let mut linear = LinearReader::new_with_options(options);
    let mut rest = bytes;
    let mut records = Vec::new();
    while let Some(event) = linear.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let take = n.min(rest.len());
                linear.insert(take).copy_from_slice(&rest[..take]);
                linear.notify_read(take);
                rest = &rest[take..];
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                if !inner_lengths_fit(opcode, data) {
                    return (records, Some(McapError::UnexpectedEoc));
                }
                match mcap::parse_record(opcode, data) {
                    Ok(record) => records.push(record.into_owned()),
                    Err(e) => return (records, Some(e)),
                }
            }
            Err(e) => return (records, Some(e)),
        }
    }
    (records, None)
}

/// The damaged file, read by offset.
struct Input {
    file: File,
    path: PathBuf,
    len: u64,
}

impl Input {
    fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io("opening the damaged file", path, e))?;
        let len = file
            .metadata()
            .map_err(|e| Error::io("reading the damaged file's size", path, e))?
            .len();
        Ok(Self {
            file,
            path: path.to_owned(),
            len,
        })
    }

    /// `n` bytes at `at` (fewer at the file's end). Callers bound `n` by
    /// the file's size or [`MAX_RECORD_BYTES`].
    fn read_at(&mut self, at: u64, n: usize) -> Result<Vec<u8>> {
        let n = n.min(self.len.saturating_sub(at) as usize);
        let mut buf = vec![0; n];
        self.file
            .seek(SeekFrom::Start(at))
            .and_then(|_| self.file.read_exact(&mut buf))
            .map_err(|e| Error::io("reading the damaged file", &self.path, e))?;
        Ok(buf)
    }

    /// The opcode and declared length of the record at `at`.
    fn framing_at(&mut self, at: u64) -> Result<(u8, u64)> {
        let b = self.read_at(at, FRAMING as usize)?;
        let mut len = [0; 8];
        len.copy_from_slice(&b[1..9]);
        Ok((b[0], u64::from_le_bytes(len)))
    }

    /// For a chunk at `at`: its header's length and the compressed size it
    /// declares, when the header is there and names a known compression.
    fn chunk_header_at(&mut self, at: u64) -> Result<Option<(u64, u64)>> {
        let fixed = self.read_at(at + FRAMING, CHUNK_HEADER_FIXED as usize)?;
        if fixed.len() < CHUNK_HEADER_FIXED as usize {
            return Ok(None);
        }
        let mut n = [0; 4];
        n.copy_from_slice(&fixed[28..32]);
        let compression_len = u64::from(u32::from_le_bytes(n));
        if compression_len > 16 {
            return Ok(None);
        }
        let rest = self.read_at(
            at + FRAMING + CHUNK_HEADER_FIXED,
            (compression_len + 8) as usize,
        )?;
        if rest.len() < (compression_len + 8) as usize {
            return Ok(None);
        }
        let (name, size) = rest.split_at(compression_len as usize);
        if !matches!(name, b"" | b"zstd" | b"lz4") {
            return Ok(None);
        }
        let mut compressed = [0; 8];
        compressed.copy_from_slice(size);
        Ok(Some((
            CHUNK_HEADER_FIXED + compression_len + 8,
            u64::from_le_bytes(compressed),
        )))
    }

    /// Whether a record (of a known opcode) begins at `at`, or the file
    /// ends there or too soon after for one to begin.
    fn record_starts_at(&mut self, at: u64) -> Result<bool> {
        if at + FRAMING > self.len {
            return Ok(true);
        }
        let (opcode, _) = self.framing_at(at)?;
        Ok((op::HEADER..=op::DATA_END).contains(&opcode))
    }

    /// Whether the record at `at` looks whole: a chunk whose header and
    /// length field agree (it may run past the file's end: a torn last
    /// chunk), or a record that fits the file and parses.
    fn whole_record_at(&mut self, at: u64) -> Result<bool> {
        if at + FRAMING > self.len {
            return Ok(false);
        }
        let (opcode, declared) = self.framing_at(at)?;
        if opcode == op::CHUNK {
            return Ok(self
                .chunk_header_at(at)?
                .is_some_and(|(header, compressed)| {
                    header.checked_add(compressed) == Some(declared) && declared <= MAX_RECORD_BYTES
                }));
        }
        let fits = declared <= MAX_RECORD_BYTES
            && at
                .checked_add(FRAMING + declared)
                .is_some_and(|end| end <= self.len);
        if !fits {
            return Ok(false);
        }
        let body = self.read_at(at + FRAMING, declared as usize)?;
        Ok(inner_lengths_fit(opcode, &body) && mcap::parse_record(opcode, &body).is_ok())
    }
}

/// The output and what has been copied into it.
struct Copy<'p> {
    writer: mcap::Writer<BufWriter<File>>,
    out: &'p Path,
    /// Input schema id → output schema id.
    schemas: HashMap<u16, u16>,
    /// Input channel id → output channel id.
    channels: HashMap<u16, u16>,
    /// The input summary's channels, for channels whose own record was lost.
    summary_channels: HashMap<u16, Arc<mcap::Channel<'static>>>,
    report: RecoverReport,
}

impl Copy<'_> {
    /// Copies one record found at `at`; `salvaged` for records of a torn chunk.
    fn take(&mut self, record: Record<'static>, at: u64, salvaged: bool) -> Result<()> {
        let out = self.out;
        let failed = |e| Error::mcap("writing the recovered file", out, e);
        match record {
            Record::Schema { header, data } => {
                if let std::collections::hash_map::Entry::Vacant(slot) =
                    self.schemas.entry(header.id)
                {
                    slot.insert(
                        self.writer
                            .add_schema(&header.name, &header.encoding, &data)
                            .map_err(failed)?,
                    );
                }
            }
            Record::Channel(c) if !self.channels.contains_key(&c.id) => {
                let schema = self.schemas.get(&c.schema_id).copied().unwrap_or(0);
                let id = self
                    .writer
                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(failed)?;
                self.channels.insert(c.id, id);
            }
            Record::Message { header, data } => {
                let Some(channel_id) = self.channel(header.channel_id)? else {
                    self.report.lost_messages += 1;
                    self.report.problem(
                        at,
                        format!(
                            "a message of channel {} whose channel record was lost",
                            header.channel_id
                        ),
                    );
                    return Ok(());
                };
                self.writer
                    .write_to_known_channel(
                        &MessageHeader {
                            channel_id,
                            ..header
                        },
                        &data,
                    )
                    .map_err(failed)?;
                self.report.messages += 1;
                if salvaged {
                    self.report.salvaged_messages += 1;
                }
            }
            Record::Metadata(m) => {
                self.writer.write_metadata(&m).map_err(failed)?;
                self.report.metadata += 1;
            }
            _ => {}
        }
        Ok(())
    }

    /// The output channel for input channel `id`: as copied, or from the
    /// input's summary when its record was in a damaged chunk.
    fn channel(&mut self, id: u16) -> Result<Option<u16>> {
        if let Some(&copied) = self.channels.get(&id) {
            return Ok(Some(copied));
        }
        let Some(channel) = self.summary_channels.get(&id).cloned() else {
            return Ok(None);
        };
        let out = self.out;
        let failed = |e| Error::mcap("writing the recovered file", out, e);
        let known = channel
            .schema
            .as_ref()
            .and_then(|schema| self.schemas.get(&schema.id).copied());
        let schema = match (&channel.schema, known) {
            (_, Some(copied)) => copied,
            (Some(schema), None) => {
                let copied = self
                    .writer
                    .add_schema(&schema.name, &schema.encoding, &schema.data)
                    .map_err(failed)?;
                self.schemas.insert(schema.id, copied);
                copied
            }
            (None, None) => 0,
        };
        let copied = self
            .writer
            .add_channel(
                schema,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )
            .map_err(failed)?;
        self.channels.insert(id, copied);
        Ok(Some(copied))
    }
}

/// Reads `out` back: it must be finished and hold exactly `messages` messages.
fn verify(out: &Path, messages: u64) -> Result<()> {
    if read_layout(out)?.is_none() {
        return Err(Error::InvalidArgument(format!(
            "the recovered file has no summary: {}",
            out.display()
        )));
    }
    let mut reader = SessionReader::open(out)?;
    let mut n = 0;
    for message in reader.by_ref() {
        message?;
        n += 1;
    }
    if n != messages {
        return Err(Error::InvalidArgument(format!(
            "the recovered file holds {n} messages, {messages} were copied: {}",
            out.display()
        )));
    }
    Ok(())
}
