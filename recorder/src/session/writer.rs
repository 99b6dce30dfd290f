//! Writing sessions: rosbag2-compatible MCAP with CDR payloads.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use crate::error::{Error, Result};
use crate::ros2msg::RosMessage;
use crate::session::{ChunkCrcs, RecordingStatistics, SessionDescription, StreamingFile};
use crate::topics;

/// How chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChunkCompression {
    /// Stored as is: the fastest to write, the largest.
    None,
    /// LZ4: fast, modest ratio (rosbag2's choice for live recording).
    Lz4,
    /// Zstandard: smaller files, more CPU.
    #[default]
    Zstd,
}

impl ChunkCompression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Self::None => None,
            Self::Lz4 => Some(mcap::Compression::Lz4),
            Self::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

/// Options for [`SessionWriter`].
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Target uncompressed chunk size; a chunk also ends at every [`SessionWriter::flush`].
    pub chunk_size_bytes: u64,
    /// Written bytes are pushed to the disk and dropped from the page cache
    /// this many bytes behind the writer (see [`super::StreamingFile`]); 0
    /// leaves the page cache to the kernel.
    pub stream_window_bytes: u64,
    /// Which CRC-32s the file carries (readers and `selfsense recover`
    /// check them).
    pub checksums: Checksums,
    /// Threads that compress lz4 or zstd chunks beside the writer's (see
    /// [`super::PooledWriter`]); 0 compresses on the writer's own thread,
    /// through the MCAP crate's writer.
    pub compression_threads: usize,
}

/// The CRC-32s a session file carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Checksums {
    /// One per chunk, over its records: every message is covered, and
    /// readers and `selfsense recover` notice a damaged chunk. As the MCAP
    /// C++ writer, and so `ros2 bag record -s mcap`, writes by default.
    #[default]
    Chunks,
    /// The chunks' and one over the whole data section (the records
    /// between chunks too), all computed by the MCAP crate, which hashes
    /// every uncompressed chunk twice on the writer's thread for them.
    All,
    /// None: the writer no longer reads what it writes, and damage goes
    /// unnoticed (rosbag2's `fastwrite` trade).
    None,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            chunk_size_bytes: 4 * 1024 * 1024,
            stream_window_bytes: super::DEFAULT_WINDOW_BYTES,
            checksums: Checksums::default(),
            compression_threads: 0,
        }
    }
}

/// Where a written message sits in the file: enough to point at it later.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageRef {
    /// Its topic.
    pub topic: String,
    /// Its sequence number on the topic's channel (0, 1, 2, …).
    pub sequence: u32,
    /// Receive time.
    pub log_time_nanos: u64,
    /// Header stamp.
    pub publish_time_nanos: u64,
}

struct ChannelState {
    id: u16,
    type_name: String,
    next_sequence: u32,
}

/// The schema of a message type selfsense does not know, stored as it came
/// (a `/tf` or `/robot_description` carried over from a bag).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ForeignSchema {
    /// rosbag2's schema name, e.g. `tf2_msgs/msg/TFMessage`.
    pub name: String,
    /// MCAP schema encoding: `ros2msg` (or empty when the source had no definition).
    pub encoding: String,
    /// The definition in rosbag2's concatenated form (may be empty).
    pub data: Vec<u8>,
}

/// Writes one session file. Call [`Self::finish`]: dropping the writer
/// without it leaves a file that only `selfsense recover` can read fully.
pub struct SessionWriter<W: Write + Seek> {
    mcap: Backend<W>,
    path: PathBuf,
    channels: HashMap<String, ChannelState>,
    schemas: HashMap<String, u16>,
    payload_bytes: u64,
    samples: super::samples::SampleTableBuilder,
    /// The last message's CDR bytes, kept for its allocation.
    scratch: Vec<u8>,
}

impl SessionWriter<StreamingFile> {
    /// Creates `path` (replacing nothing: an existing file is an error) and
    /// writes the header and the session description.
    pub fn create(
        path: &Path,
        description: &SessionDescription,
        options: &WriterOptions,
    ) -> Result<Self> {
        let file = crate::session::create_new(path, "creating the session file")?;
        Self::new(
            StreamingFile::new(file, options.stream_window_bytes),
            path,
            description,
            options,
        )
    }
}

impl<W: Write + Seek> SessionWriter<W> {
    /// Starts a session on any seekable sink; `path` is only used in errors.
    pub fn new(
        sink: W,
        path: &Path,
        description: &SessionDescription,
        options: &WriterOptions,
    ) -> Result<Self> {
        let library = concat!("selfsense ", env!("CARGO_PKG_VERSION"));
        let mcap =
            if options.compression != ChunkCompression::None && options.compression_threads > 0 {
                Backend::Pooled(Box::new(
                    super::PooledWriter::new(
                        sink,
                        (topics::ROS2_PROFILE, library),
                        options.compression,
                        options.compression_threads,
                        options.chunk_size_bytes,
                        (
                            options.checksums != Checksums::None,
                            options.checksums == Checksums::All,
                        ),
                    )
                    .map_err(|e| Error::mcap("starting the file", path, e))?,
                ))
            } else {
                Backend::Mcap(Box::new(Self::mcap_writer(sink, path, options, library)?))
            };
        let mut writer = Self {
            mcap,
            path: path.to_owned(),
            channels: HashMap::new(),
            schemas: HashMap::new(),
            payload_bytes: 0,
            samples: super::samples::SampleTableBuilder::default(),
            scratch: Vec::new(),
        };
        writer.write_metadata(topics::SESSION_METADATA, description.to_metadata())?;
        Ok(writer)
    }

    fn mcap_writer(
        sink: W,
        path: &Path,
        options: &WriterOptions,
        library: &str,
    ) -> Result<mcap::Writer<ChunkCrcs<W>>> {
        let fill_in_crcs =
            options.checksums == Checksums::Chunks && options.compression == ChunkCompression::None;
        mcap::WriteOptions::new()
            .profile(topics::ROS2_PROFILE)
            .library(library)
            .compression(options.compression.to_mcap())
            .chunk_size(Some(options.chunk_size_bytes))
            // Uncompressed chunks' CRCs are filled in by `ChunkCrcs`, which
            // reads each byte once where the MCAP crate reads it twice; the
            // crate computes the rest (compressed chunks' and, for `All`,
            // the data section's, which covers the chunk headers as the
            // crate writes them).
            .calculate_chunk_crcs(options.checksums != Checksums::None && !fill_in_crcs)
            .calculate_data_section_crc(options.checksums == Checksums::All)
            .create(
                ChunkCrcs::new(sink, fill_in_crcs)
                    .map_err(|e| Error::io("starting the file", path, e))?,
            )
            .map_err(|e| Error::mcap("starting the file", path, e))
    }

    /// Payload bytes written so far (before compression).
    #[must_use]
    pub fn payload_bytes(&self) -> u64 {
        self.payload_bytes
    }

    /// Serialises `message` to CDR and writes it on `topic`; MCAP's log time is
    /// `log_time_nanos` (receive time), its publish time the header stamp.
    pub fn write<M: RosMessage>(
        &mut self,
        topic: &str,
        message: &M,
        log_time_nanos: u64,
    ) -> Result<MessageRef> {
        let mut w = crate::ros2msg::CdrWriter::reuse(std::mem::take(&mut self.scratch));
        message.encode_fields(&mut w);
        let payload = w.into_bytes();
        let written = self.write_cdr::<M>(topic, &payload, log_time_nanos, message.stamp_nanos());
        self.scratch = payload;
        written
    }

    /// Writes an already serialised CDR payload of type `M` (as received off the wire).
    pub fn write_cdr<M: RosMessage>(
        &mut self,
        topic: &str,
        payload: &[u8],
        log_time_nanos: u64,
        publish_time_nanos: u64,
    ) -> Result<MessageRef> {
        let written = self.write_payload(
            topic,
            M::TYPE_NAME,
            || (String::from("ros2msg"), M::schema_text().into_bytes()),
            payload,
            (log_time_nanos, publish_time_nanos),
        )?;
        self.samples.observe(
            M::TYPE_NAME,
            topic,
            written.sequence,
            log_time_nanos,
            payload,
        );
        Ok(written)
    }

    /// Writes a CDR payload of a type selfsense does not decode, on a
    /// channel with `schema` (the first message on `topic` fixes it).
    pub fn write_foreign(
        &mut self,
        topic: &str,
        schema: &ForeignSchema,
        payload: &[u8],
        log_time_nanos: u64,
        publish_time_nanos: u64,
    ) -> Result<MessageRef> {
        self.write_payload(
            topic,
            &schema.name,
            || (schema.encoding.clone(), schema.data.clone()),
            payload,
            (log_time_nanos, publish_time_nanos),
        )
    }

    fn write_payload(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: impl FnOnce() -> (String, Vec<u8>),
        payload: &[u8],
        (log_time_nanos, publish_time_nanos): (u64, u64),
    ) -> Result<MessageRef> {
        let channel = self.channel(topic, type_name, schema)?;
        let sequence = channel.next_sequence;
        channel.next_sequence += 1;
        let header = MessageHeader {
            channel_id: channel.id,
            sequence,
            log_time: log_time_nanos,
            publish_time: publish_time_nanos,
        };
        self.mcap
            .write_to_known_channel(&header, payload)
            .map_err(|e| Error::mcap("writing a message", &self.path, e))?;
        self.payload_bytes += payload.len() as u64;
        Ok(MessageRef {
            topic: topic.to_owned(),
            sequence,
            log_time_nanos,
            publish_time_nanos,
        })
    }

    /// The channel of `topic`, added (with its schema, made by `schema`:
    /// encoding and data) on its first message.
    fn channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: impl FnOnce() -> (String, Vec<u8>),
    ) -> Result<&mut ChannelState> {
        if let Some(existing) = self.channels.get(topic) {
            if existing.type_name != type_name {
                return Err(Error::InvalidArgument(format!(
                    "topic {topic} carries {} already; cannot also write {type_name}",
                    existing.type_name,
                )));
            }
        } else {
            let schema_id = if let Some(id) = self.schemas.get(type_name) {
                *id
            } else {
                let (encoding, data) = schema();
                let id = self
                    .mcap
                    .add_schema(type_name, &encoding, &data)
                    .map_err(|e| Error::mcap("adding a schema", &self.path, e))?;
                self.schemas.insert(type_name.to_owned(), id);
                id
            };
            let id = self
                .mcap
                .add_channel(schema_id, topic, "cdr")
                .map_err(|e| Error::mcap("adding a channel", &self.path, e))?;
            self.channels.insert(
                topic.to_owned(),
                ChannelState {
                    id,
                    type_name: type_name.to_owned(),
                    next_sequence: 0,
                },
            );
        }
        Ok(self
            .channels
            .get_mut(topic)
            .expect("channel inserted above"))
    }

    /// Stores the recorder's statistics (drops and malformed messages per topic).
    pub fn write_statistics(&mut self, statistics: &RecordingStatistics) -> Result<()> {
        self.write_metadata(topics::STATISTICS_METADATA, statistics.to_metadata())
    }

    fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<()> {
        self.mcap
            .write_metadata(&Metadata {
                name: name.to_owned(),
                metadata,
            })
            .map_err(|e| Error::mcap("writing metadata", &self.path, e))
    }

    /// Ends the current chunk and pushes it to the operating system, so a
    /// crash after this loses nothing written before it.
    pub fn flush(&mut self) -> Result<()> {
        self.mcap
            .flush()
            .map_err(|e| Error::mcap("flushing a chunk", &self.path, e))
    }

    /// Writes the sample table (see [`super::samples`]), the summary and
    /// the footer, and flushes the file.
    pub fn finish(mut self) -> Result<W> {
        if let Some(table) = std::mem::take(&mut self.samples).finish() {
            let now = super::unix_nanos_now();
            self.mcap
                .attach(&mcap::Attachment {
                    log_time: now,
                    create_time: now,
                    name: super::samples::SAMPLE_TABLE.to_owned(),
                    media_type: "application/x-selfsense-samples".to_owned(),
                    data: std::borrow::Cow::Owned(table),
                })
                .map_err(|e| Error::mcap("writing the sample table", &self.path, e))?;
        }
        self.mcap
            .finish()
            .map_err(|e| Error::mcap("finishing the file", &self.path, e))?;
        let mut sink = self.mcap.into_inner();
        sink.flush()
            .map_err(|e| Error::io("flushing the session file", &self.path, e))?;
        Ok(sink)
    }
}

/// Where a session's records go: the MCAP crate's writer, or the pooled one
/// (chunks compressed on their own threads).
enum Backend<W: Write + Seek> {
    Mcap(Box<mcap::Writer<ChunkCrcs<W>>>),
    Pooled(Box<super::PooledWriter<W>>),
}

impl<W: Write + Seek> Backend<W> {
    fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> mcap::McapResult<u16> {
        match self {
            Self::Mcap(w) => w.add_schema(name, encoding, data),
            Self::Pooled(w) => w.add_schema(name, encoding, data),
        }
    }

    fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        encoding: &str,
    ) -> mcap::McapResult<u16> {
        match self {
            Self::Mcap(w) => w.add_channel(schema_id, topic, encoding, &BTreeMap::new()),
            Self::Pooled(w) => w.add_channel(schema_id, topic, encoding),
        }
    }

    fn write_to_known_channel(
        &mut self,
        header: &MessageHeader,
        payload: &[u8],
    ) -> mcap::McapResult<()> {
        match self {
            Self::Mcap(w) => w.write_to_known_channel(header, payload),
            Self::Pooled(w) => w.write_to_known_channel(header, payload),
        }
    }

    fn write_metadata(&mut self, metadata: &Metadata) -> mcap::McapResult<()> {
        match self {
            Self::Mcap(w) => w.write_metadata(metadata),
            Self::Pooled(w) => w.write_metadata(metadata),
        }
    }

    fn attach(&mut self, attachment: &mcap::Attachment<'_>) -> mcap::McapResult<()> {
        match self {
            Self::Mcap(w) => w.attach(attachment),
            Self::Pooled(w) => w.attach(attachment),
        }
    }

    fn flush(&mut self) -> mcap::McapResult<()> {
        match self {
            Self::Mcap(w) => w.flush(),
            Self::Pooled(w) => w.flush(),
        }
    }

    fn finish(&mut self) -> mcap::McapResult<()> {
        match self {
            Self::Mcap(w) => w.finish().map(drop),
            Self::Pooled(w) => w.finish(),
        }
    }

    fn into_inner(self) -> W {
        match self {
            Self::Mcap(w) => (*w).into_inner().into_inner(),
            Self::Pooled(w) => (*w).into_inner(),
        }
    }
}
