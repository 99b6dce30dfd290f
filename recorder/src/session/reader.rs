//! Reading sessions back, streaming: memory stays bounded by the largest
//! chunk, whatever the file's size.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result};
use crate::ros2msg::RosMessage;
use crate::session::{RecordingStatistics, SessionDescription};
use crate::topics;

/// A channel of the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// MCAP channel id.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Schema name, e.g. `sensor_msgs/msg/Image`; empty without a schema.
    pub schema_name: String,
    /// Schema encoding, e.g. `ros2msg`.
    pub schema_encoding: String,
    /// Message encoding, e.g. `cdr`.
    pub message_encoding: String,
}

/// One message as stored, not yet decoded.
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// Sequence number on the channel.
    pub sequence: u32,
    /// Receive time.
    pub log_time_nanos: u64,
    /// Header stamp.
    pub publish_time_nanos: u64,
    /// The CDR payload.
    pub payload: Vec<u8>,
}

impl RawMessage {
    /// Decodes the payload as `M`, checking the channel's type first.
    pub fn decode<M: RosMessage>(&self) -> Result<M> {
        if self.channel.schema_name != M::TYPE_NAME {
            return Err(Error::InvalidArgument(format!(
                "topic {} carries {}, not {}",
                self.channel.topic,
                self.channel.schema_name,
                M::TYPE_NAME
            )));
        }
        M::from_cdr(&self.payload).map_err(|source| Error::Cdr {
            topic: self.channel.topic.clone(),
            sequence: self.sequence,
            source,
        })
    }

    /// Whether this message is of type `M`.
    #[must_use]
    pub fn is<M: RosMessage>(&self) -> bool {
        self.channel.schema_name == M::TYPE_NAME
    }
}

/// Streams the messages of one session file in file order.
pub struct SessionReader<R: Read> {
    source: R,
    path: PathBuf,
    linear: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    description: Option<SessionDescription>,
    statistics: Option<RecordingStatistics>,
    pending: Option<RawMessage>,
    /// The error reading ahead for the description stopped on.
    pending_error: Option<Error>,
    bytes_read: u64,
    failed: bool,
    /// Schema names whose messages are passed over without a copy.
    skipped_schemas: Vec<String>,
}

/// The longest record (a chunk, decompressed or not, or a record in one)
/// that a reader accepts. Lengths come from the file, so one flipped bit
/// could otherwise ask for terabytes; no session the recorder writes comes
/// near it (its chunks are a few MiB).
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// How the readers read a data section: records (and decompressed chunks)
/// no longer than [`MAX_RECORD_BYTES`], each chunk's CRC checked before any of its records
/// is handed out (so damaged data is never used), and a file cut at a
/// record boundary (a killed recorder, a full disk) ends cleanly without
/// its footer.
pub(crate) fn linear_options() -> LinearReaderOptions {
    LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_RECORD_BYTES as usize)
}

impl SessionReader<BufReader<File>> {
    /// Opens `path` and reads up to the session description.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io("opening the session file", path, e))?;
        Self::new(BufReader::with_capacity(1 << 20, file), path)
    }
}

impl<R: Read> SessionReader<R> {
    /// Reads a session from any byte source; `path` is only used in errors.
    pub fn new(source: R, path: &Path) -> Result<Self> {
        let mut reader = Self {
            source,
            path: path.to_owned(),
            linear: LinearReader::new_with_options(linear_options()),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            description: None,
            statistics: None,
            pending: None,
            pending_error: None,
            bytes_read: 0,
            failed: false,
            skipped_schemas: Vec::new(),
        };
        // The writer puts the description first; stop at the first message.
        // Damage after the description is kept for the first `next`, so
        // what came before it is still known; damage before it (not an
        // MCAP file at all) is the opening's error.
        match reader.next_raw() {
            Some(Ok(first)) => reader.pending = Some(first),
            Some(Err(e)) if reader.description.is_some() => reader.pending_error = Some(e),
            Some(Err(e)) => return Err(e),
            None => {}
        }
        Ok(reader)
    }

    /// The session description, if the file has one.
    #[must_use]
    pub fn description(&self) -> Option<&SessionDescription> {
        self.description.as_ref()
    }

    /// The description, or an error telling the user what to do.
    pub fn require_description(&self) -> Result<&SessionDescription> {
        super::description::required(self.description.as_ref(), &self.path)
    }

    /// The recorder's statistics; known once the reader has passed them
    /// (they are written at the end, so after the last message).
    #[must_use]
    pub fn statistics(&self) -> Option<&RecordingStatistics> {
        self.statistics.as_ref()
    }

    /// Channels seen so far, by id.
    #[must_use]
    pub fn channels(&self) -> &HashMap<u16, Arc<ChannelInfo>> {
        &self.channels
    }

    /// Bytes of the file consumed so far.
    #[must_use]
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    /// The file this reader reads.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Passes over the messages of these schemas (e.g. images, when only the
    /// small messages are wanted) without copying their payloads. The
    /// message already read ahead for the description is dropped too.
    #[must_use]
    pub fn skipping(mut self, schema_names: &[&str]) -> Self {
        self.skipped_schemas = schema_names.iter().map(|s| (*s).to_owned()).collect();
        if self
            .pending
            .as_ref()
            .is_some_and(|m| self.skipped_schemas.contains(&m.channel.schema_name))
        {
            self.pending = None;
        }
        self
    }

    /// Reads every remaining message, so that trailing metadata is known.
    pub fn drain(&mut self) -> Result<()> {
        for message in self.by_ref() {
            message?;
        }
        Ok(())
    }

    fn next_raw(&mut self) -> Option<Result<RawMessage>> {
        if self.failed {
            return None;
        }
        loop {
            let event = match self.linear.next_event()? {
                Ok(event) => event,
                Err(e) => {
                    self.failed = true;
                    return Some(Err(Error::mcap_read(
                        "reading",
                        &self.path,
                        self.bytes_read,
                        e,
                    )));
                }
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.linear.insert(n);
                    match self.source.read(buf) {
                        Ok(read) => {
                            self.bytes_read += read as u64;
                            self.linear.notify_read(read);
                        }
                        Err(e) => {
                            self.failed = true;
                            return Some(Err(Error::io("reading the session file", &self.path, e)));
                        }
                    }
                }
                LinearReadEvent::Record { data, opcode } => {
                    if !inner_lengths_fit(opcode, data) {
                        self.failed = true;
                        return Some(Err(Error::Damaged {
                            problem: format!(
                                "a record (opcode {opcode:#04x}) holds a length longer than the record"
                            ),
                            offset: self.bytes_read,
                            path: self.path.clone(),
                        }));
                    }
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(record) => record,
                        Err(e) => {
                            self.failed = true;
                            return Some(Err(Error::mcap("parsing a record", &self.path, e)));
                        }
                    };
                    match record {
                        Record::Schema { header, .. } => {
                            self.schemas
                                .insert(header.id, (header.name, header.encoding));
                        }
                        Record::Channel(channel) => {
                            let (schema_name, schema_encoding) = self
                                .schemas
                                .get(&channel.schema_id)
                                .cloned()
                                .unwrap_or_default();
                            self.channels.insert(
                                channel.id,
                                Arc::new(ChannelInfo {
                                    id: channel.id,
                                    topic: channel.topic,
                                    schema_name,
                                    schema_encoding,
                                    message_encoding: channel.message_encoding,
                                }),
                            );
                        }
                        Record::Message { header, data } => {
                            let Some(channel) = self.channels.get(&header.channel_id) else {
                                self.failed = true;
                                return Some(Err(Error::mcap(
                                    "reading",
                                    &self.path,
                                    mcap::McapError::UnknownChannel(
                                        header.sequence,
                                        header.channel_id,
                                    ),
                                )));
                            };
                            if self.skipped_schemas.contains(&channel.schema_name) {
                                continue;
                            }
                            return Some(Ok(RawMessage {
                                channel: Arc::clone(channel),
                                sequence: header.sequence,
                                log_time_nanos: header.log_time,
                                publish_time_nanos: header.publish_time,
                                payload: data.into_owned(),
                            }));
                        }
                        Record::DataEnd(_) | Record::Footer(_) => {
                            self.failed = true;
                            return None;
                        }
                        Record::Metadata(metadata) => {
                            if let Err(e) = self.take_metadata(&metadata.name, &metadata.metadata) {
                                self.failed = true;
                                return Some(Err(e));
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
    }

    fn take_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        match name {
            topics::SESSION_METADATA => {
                let description = SessionDescription::from_metadata(map).map_err(|problem| {
                    Error::Description {
                        problem,
                        path: self.path.clone(),
                    }
                })?;
                self.description = Some(description);
            }
            topics::STATISTICS_METADATA => {
                self.statistics = Some(RecordingStatistics::from_metadata(map));
            }
            _ => {}
        }
        Ok(())
    }
}

impl<R: Read> Iterator for SessionReader<R> {
    type Item = Result<RawMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(pending) = self.pending.take() {
            return Some(Ok(pending));
        }
        if let Some(e) = self.pending_error.take() {
            return Some(Err(e));
        }
        self.next_raw()
    }
}

/// The chunk layout of a finished file, from its summary section (read by
/// seeking to the footer; the data section is not read).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct FileLayout {
    /// Number of chunks.
    pub chunks: usize,
    /// Chunk compressions used (`""` for none), sorted.
    pub compressions: Vec<String>,
    /// Sum of the chunks' compressed sizes.
    pub compressed_bytes: u64,
    /// Sum of the chunks' uncompressed sizes.
    pub uncompressed_bytes: u64,
    /// Chunks whose header carries a CRC-32 of their records (0 is the
    /// format's "not computed": `record --checksums none`).
    pub checksummed_chunks: usize,
    /// Whether the data section's end carries a CRC-32 of the whole data
    /// section (`record --checksums all`).
    pub data_section_crc: bool,
}

/// Reads the summary section of `path` (channels, schemas, chunk indexes) by
/// seeking to the footer; the data section is not read. `Ok(None)` when the
/// file has none (it was not finished: see `selfsense recover`).
pub fn read_summary(path: &Path) -> Result<Option<mcap::Summary>> {
    use std::io::Seek;

    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};

    let mut file = File::open(path).map_err(|e| Error::io("opening the session file", path, e))?;
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        let Ok(event) = event else {
            return Ok(None);
        };
        match event {
            // A file too short for a footer asks for a seek before its start:
            // that, like any read failure here, means "no usable summary".
            SummaryReadEvent::ReadRequest(n) => match file.read(reader.insert(n)) {
                Ok(read) => reader.notify_read(read),
                Err(_) => return Ok(None),
            },
            SummaryReadEvent::SeekRequest(to) => match file.seek(to) {
                Ok(pos) => reader.notify_seeked(pos),
                Err(_) => return Ok(None),
            },
        }
    }
    Ok(reader.finish())
}

/// The chunk layout of `path`, from its summary section. `Ok(None)` when the
/// file has none (it was not finished: see `selfsense recover`).
pub fn read_layout(path: &Path) -> Result<Option<FileLayout>> {
    let Some(summary) = read_summary(path)? else {
        return Ok(None);
    };
    let mut compressions: Vec<String> = summary
        .chunk_indexes
        .iter()
        .map(|c| c.compression.clone())
        .collect();
    compressions.sort();
    compressions.dedup();
    // One open file for both header reads.
    let mut file = File::open(path).map_err(|e| Error::io("opening the session file", path, e))?;
    let checksummed_chunks = count_checksummed_chunks(&mut file, path, &summary.chunk_indexes)?;
    let data_section_crc = read_data_section_crc(&mut file, path)?.is_some_and(|crc| crc != 0);
    Ok(Some(FileLayout {
        chunks: summary.chunk_indexes.len(),
        compressions,
        compressed_bytes: summary
            .chunk_indexes
            .iter()
            .map(|c| c.compressed_size)
            .sum(),
        uncompressed_bytes: summary
            .chunk_indexes
            .iter()
            .map(|c| c.uncompressed_size)
            .sum(),
        checksummed_chunks,
        data_section_crc,
    }))
}

/// The CRC field of the Data End record, found from the footer: the file
/// ends with the footer (opcode, length, summary start, summary offset
/// start, summary CRC: 29 bytes) and the magic (8); the data section ends
/// where the summary starts (or at the footer, without one), and its last
/// record is Data End (opcode, length, CRC: 13 bytes). `None` when the file
/// does not end that way.
fn read_data_section_crc(file: &mut File, path: &Path) -> Result<Option<u32>> {
    use std::io::{Seek, SeekFrom};

    const FOOTER: u64 = 1 + 8 + 8 + 8 + 4;
    const DATA_END: u64 = 1 + 8 + 4;
    let read_at = |file: &mut File, at: u64, buf: &mut [u8]| {
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.read_exact(buf))
            .map_err(|e| Error::io("reading the file's footer", path, e))
    };
    let len = file
        .metadata()
        .map_err(|e| Error::io("reading the file's size", path, e))?
        .len();
    let Some(footer_at) = len.checked_sub(mcap::MAGIC.len() as u64 + FOOTER) else {
        return Ok(None);
    };
    let mut footer = [0u8; FOOTER as usize];
    read_at(file, footer_at, &mut footer)?;
    if footer[0] != mcap::records::op::FOOTER {
        return Ok(None);
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().expect("8 bytes"));
    let data_end = if summary_start == 0 {
        footer_at
    } else {
        summary_start
    };
    let Some(at) = data_end.checked_sub(DATA_END) else {
        return Ok(None);
    };
    let mut record = [0u8; DATA_END as usize];
    read_at(file, at, &mut record)?;
    let length = u64::from_le_bytes(record[1..9].try_into().expect("8 bytes"));
    if record[0] != mcap::records::op::DATA_END || length != 4 {
        return Ok(None);
    }
    Ok(Some(u32::from_le_bytes(
        record[9..13].try_into().expect("4 bytes"),
    )))
}

/// Checks the data of one chunk, read through the summary's chunk index, as
/// the streaming reader does: `data` (the chunk's records, as stored) must
/// be as long as the index says, and an uncompressed chunk's CRC, when its
/// header has one, must match. Compressed chunks' CRCs cover the
/// decompressed records, which the indexed reader does not hand out, so
/// only their length is checked here.
pub fn verify_chunk_data(
    file: &mut File,
    path: &Path,
    chunk: &mcap::records::ChunkIndex,
    data: &[u8],
) -> Result<()> {
    use std::io::{Seek, SeekFrom};

    if data.len() as u64 != chunk.compressed_size {
        return Err(Error::Damaged {
            problem: format!(
                "a chunk holds {} bytes, its index says {}",
                data.len(),
                chunk.compressed_size
            ),
            offset: chunk.chunk_start_offset,
            path: path.to_owned(),
        });
    }
    if !chunk.compression.is_empty() {
        return Ok(());
    }
    let mut crc = [0u8; 4];
    file.seek(SeekFrom::Start(
        chunk.chunk_start_offset + super::chunk_crc::CRC_OFFSET,
    ))
    .and_then(|_| file.read_exact(&mut crc))
    .map_err(|e| Error::io("reading a chunk header", path, e))?;
    let saved = u32::from_le_bytes(crc);
    let calculated = crc32fast::hash(data);
    if saved != 0 && saved != calculated {
        return Err(Error::mcap_read(
            "reading a chunk",
            path,
            chunk.chunk_start_offset,
            mcap::McapError::BadChunkCrc { saved, calculated },
        ));
    }
    Ok(())
}

/// Reads the CRC field of each indexed chunk's header (see
/// [`super::chunk_crc::CRC_OFFSET`]).
fn count_checksummed_chunks(
    file: &mut File,
    path: &Path,
    chunks: &[mcap::records::ChunkIndex],
) -> Result<usize> {
    use std::io::{Seek, SeekFrom};

    let mut checksummed = 0;
    for chunk in chunks {
        let mut crc = [0u8; 4];
        file.seek(SeekFrom::Start(
            chunk.chunk_start_offset + super::chunk_crc::CRC_OFFSET,
        ))
        .and_then(|_| file.read_exact(&mut crc))
        .map_err(|e| Error::io("reading a chunk header", path, e))?;
        if u32::from_le_bytes(crc) != 0 {
            checksummed += 1;
        }
    }
    Ok(checksummed)
}

/// Whether every length inside a record's body fits in the body. The MCAP
/// library reserves what a string's, map's or byte array's length says
/// before it reads the bytes, so a flipped bit in one (a 4 GiB string in a
/// 300-byte record) would otherwise allocate gigabytes; callers treat a
/// record that fails this as damaged, without parsing it.
pub(crate) fn inner_lengths_fit(opcode: u8, body: &[u8]) -> bool {
    use mcap::records::op;

    let mut w = Walk { body, at: 0 };
    match opcode {
        op::HEADER => w.string(body.len()) && w.string(body.len()),
        op::SCHEMA => w.skip(2) && w.string(body.len()) && w.string(body.len()) && w.bytes32(),
        op::CHANNEL => w.skip(4) && w.string(body.len()) && w.string(body.len()) && w.string_map(),
        op::METADATA => w.string(body.len()) && w.string_map(),
        op::MESSAGE_INDEX => w.skip(2) && w.bytes32(),
        op::ATTACHMENT => w.skip(16) && w.string(body.len()) && w.string(body.len()) && w.bytes64(),
        op::ATTACHMENT_INDEX => w.skip(40) && w.string(body.len()) && w.string(body.len()),
        op::METADATA_INDEX => w.skip(16) && w.string(body.len()),
        op::STATISTICS => w.skip(8 + 2 + 4 + 4 + 4 + 4 + 8 + 8) && w.bytes32(),
        op::CHUNK_INDEX => w.skip(32) && w.bytes32() && w.skip(8) && w.string(body.len()),
        _ => true,
    }
}

/// Reads a record body's length prefixes, checking each against what is left.
struct Walk<'b> {
    body: &'b [u8],
    at: usize,
}

impl Walk<'_> {
    fn skip(&mut self, n: usize) -> bool {
        self.at = self.at.saturating_add(n);
        self.at <= self.body.len()
    }

    fn length(&mut self, width: usize) -> Option<usize> {
        let bytes = self.body.get(self.at..self.at.checked_add(width)?)?;
        self.at += width;
        let mut le = [0u8; 8];
        le[..width].copy_from_slice(bytes);
        usize::try_from(u64::from_le_bytes(le)).ok()
    }

    /// A `u32`-prefixed string (or byte run) ending by `end`.
    fn string(&mut self, end: usize) -> bool {
        self.length(4)
            .is_some_and(|n| self.at.checked_add(n).is_some_and(|e| e <= end) && self.skip(n))
    }

    fn bytes32(&mut self) -> bool {
        self.string(self.body.len())
    }

    fn bytes64(&mut self) -> bool {
        self.length(8).is_some_and(|n| {
            self.at.checked_add(n).is_some_and(|e| e <= self.body.len()) && self.skip(n)
        })
    }

    /// A `u32` byte length, then string keys and values that end inside it.
    fn string_map(&mut self) -> bool {
        let Some(n) = self.length(4) else {
            return false;
        };
        let Some(end) = self.at.checked_add(n).filter(|&e| e <= self.body.len()) else {
            return false;
        };
        while self.at < end {
            if !(self.string(end) && self.string(end)) {
                return false;
            }
        }
        true
    }
}
