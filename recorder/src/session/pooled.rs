//! An MCAP writer whose chunks are compressed on a pool of threads.
//!
//! The MCAP crate (0.26) compresses an lz4 chunk on the thread that writes
//! the messages, and the end of a zstd chunk waits for its frame, so a
//! recorder's writer thread spends its time compressing. [`PooledWriter`]
//! builds each chunk's records on the calling thread, hands the sealed chunk
//! to one of its compressing threads and goes on with the next; compressed
//! chunks are written in their order as they come back, each followed by
//! its message indexes. At the end it writes the summary the MCAP crate
//! writes: schemas, channels, statistics, chunk, attachment and metadata
//! indexes, summary offsets and the footer, with the summary's CRC.
//!
//! Each chunk begins with the schema and channel records of the channels
//! whose messages it holds, so a chunk read on its own (by `selfsense
//! recover`, or an indexed reader) needs nothing from the rest of the file.
//!
//! When every compressing thread is busy and the chunks waiting for them
//! reach [`PooledWriter::MAX_WAITING_PER_THREAD`] a thread, the writer waits
//! for the oldest: a recorder then falls behind its source, and its queue
//! drops and counts messages, as it does for a slow disk.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::{self, Write};

use crossbeam_channel::{Receiver, Sender};
use mcap::McapResult;
use mcap::records::{MessageHeader, op};

use super::writer::ChunkCompression;

/// A record's opcode and length.
const FRAMING_BYTES: u64 = 1 + 8;
/// A message record's header: channel, sequence, log and publish times.
const MESSAGE_HEADER_BYTES: u64 = 2 + 4 + 8 + 8;

/// A record's body, built field by field in MCAP's little-endian layout.
#[derive(Debug, Default)]
struct Body(Vec<u8>);

impl Body {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A string: its byte length (u32), then its bytes.
    fn string(&mut self, s: &str) -> &mut Self {
        self.u32(len_u32(s.len())).bytes(s.as_bytes())
    }
    fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend_from_slice(b);
        self
    }
    /// A map of strings: the entries' byte length (u32), then each key and value.
    fn string_map(&mut self, map: &BTreeMap<String, String>) -> &mut Self {
        let len: usize = map.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
        self.u32(len_u32(len));
        for (k, v) in map {
            self.string(k).string(v);
        }
        self
    }
    /// A map of channel ids to u64s: the entries' byte length, then each pair.
    fn id_map(&mut self, map: &BTreeMap<u16, u64>) -> &mut Self {
        self.u32(len_u32(map.len() * (2 + 8)));
        for (k, v) in map {
            self.u16(*k).u64(*v);
        }
        self
    }
    /// The whole record: opcode, length and this body.
    fn record(&self, opcode: u8) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.0.len() + FRAMING_BYTES as usize);
        push_framing(&mut out, opcode, self.0.len() as u64);
        out.extend_from_slice(&self.0);
        out
    }
}

fn len_u32(len: usize) -> u32 {
    // Strings and maps here are names, topics and schema texts; a session's
    // caller never hands over 4 GiB of them.
    u32::try_from(len).expect("an MCAP string or map over 4 GiB")
}

fn push_framing(out: &mut Vec<u8>, opcode: u8, len: u64) {
    out.push(opcode);
    out.extend_from_slice(&len.to_le_bytes());
}

/// A schema as the summary repeats it.
#[derive(Debug, Clone)]
struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

impl Schema {
    fn record(&self, id: u16) -> Vec<u8> {
        Body::default()
            .u16(id)
            .string(&self.name)
            .string(&self.encoding)
            .u32(len_u32(self.data.len()))
            .bytes(&self.data)
            .record(op::SCHEMA)
    }
}

/// A channel as the summary repeats it.
#[derive(Debug, Clone)]
struct Channel {
    schema_id: u16,
    topic: String,
    message_encoding: String,
}

impl Channel {
    fn record(&self, id: u16) -> Vec<u8> {
        Body::default()
            .u16(id)
            .u16(self.schema_id)
            .string(&self.topic)
            .string(&self.message_encoding)
            .string_map(&BTreeMap::new())
            .record(op::CHANNEL)
    }
}

/// The chunk being filled.
#[derive(Debug, Default)]
struct OpenChunk {
    records: Vec<u8>,
    /// Log-time bounds of its messages.
    bounds: Option<(u64, u64)>,
    /// Per channel, each message's log time and offset in `records`.
    indexes: BTreeMap<u16, Vec<(u64, u64)>>,
    /// Channels whose schema and channel records are in it.
    channels: BTreeSet<u16>,
}

/// A chunk handed to the pool.
struct Job {
    records: Vec<u8>,
    done: Sender<io::Result<Compressed>>,
}

/// What a compressing thread gives back.
struct Compressed {
    data: Vec<u8>,
    uncompressed_crc: u32,
    /// The chunk's records, cleared, for the next chunk to reuse.
    spare: Vec<u8>,
}

/// A chunk in the pool, waiting for its turn to be written.
struct Waiting {
    done: Receiver<io::Result<Compressed>>,
    bounds: (u64, u64),
    uncompressed_size: u64,
    indexes: BTreeMap<u16, Vec<(u64, u64)>>,
}

/// The sink, with its position and, when asked, the CRC of everything
/// written so far (the data section's).
struct Counted<W> {
    inner: W,
    position: u64,
    crc: Option<crc32fast::Hasher>,
}

impl<W: Write> Counted<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        if let Some(crc) = &mut self.crc {
            crc.update(bytes);
        }
        self.position += bytes.len() as u64;
        Ok(())
    }
}

/// Writes one MCAP file with its chunks compressed on `threads` threads.
pub struct PooledWriter<W: Write> {
    out: Counted<W>,
    compression: ChunkCompression,
    chunk_size: u64,
    open: OpenChunk,
    jobs: Option<Sender<Job>>,
    workers: Vec<std::thread::JoinHandle<()>>,
    waiting: VecDeque<Waiting>,
    max_waiting: usize,
    spare: Vec<Vec<u8>>,
    schemas: BTreeMap<u16, Schema>,
    channels: BTreeMap<u16, Channel>,
    chunk_indexes: Vec<Vec<u8>>,
    attachment_indexes: Vec<Vec<u8>>,
    metadata_indexes: Vec<Vec<u8>>,
    message_counts: BTreeMap<u16, u64>,
    bounds: Option<(u64, u64)>,
}

impl<W: Write> PooledWriter<W> {
    /// Chunks that may wait for a compressing thread, per thread, before
    /// the writer waits for the oldest.
    pub const MAX_WAITING_PER_THREAD: usize = 2;

    /// Starts the file on `sink` (magic and header) and the pool's threads.
    /// `compression` is lz4 or zstd; `data_section_crc` adds the CRC of
    /// the whole data section, `chunk_crcs` each chunk's.
    pub fn new(
        sink: W,
        (profile, library): (&str, &str),
        compression: ChunkCompression,
        threads: usize,
        chunk_size: u64,
        (chunk_crcs, data_section_crc): (bool, bool),
    ) -> McapResult<Self> {
        assert!(
            compression != ChunkCompression::None,
            "a pool compresses chunks"
        );
        let threads = threads.max(1);
        let (jobs, queue) = crossbeam_channel::unbounded::<Job>();
        let mut workers = Vec::with_capacity(threads);
        for n in 0..threads {
            let queue = queue.clone();
            let worker = std::thread::Builder::new()
                .name(format!("chunk-compress-{n}"))
                .spawn(move || {
                    for job in queue {
                        let _ = job
                            .done
                            .send(compress(job.records, compression, chunk_crcs));
                    }
                })?;
            workers.push(worker);
        }
        let mut writer = Self {
            out: Counted {
                inner: sink,
                position: 0,
                crc: data_section_crc.then(crc32fast::Hasher::new),
            },
            compression,
            chunk_size,
            open: OpenChunk::default(),
            jobs: Some(jobs),
            workers,
            waiting: VecDeque::new(),
            max_waiting: threads * Self::MAX_WAITING_PER_THREAD,
            spare: Vec::new(),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            chunk_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            message_counts: BTreeMap::new(),
            bounds: None,
        };
        writer.out.put(mcap::MAGIC)?;
        let header = Body::default()
            .string(profile)
            .string(library)
            .record(op::HEADER);
        writer.out.put(&header)?;
        Ok(writer)
    }

    /// Adds a schema; its id (1, 2, …).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> McapResult<u16> {
        let id =
            u16::try_from(self.schemas.len() + 1).map_err(|_| mcap::McapError::TooManySchemas)?;
        self.schemas.insert(
            id,
            Schema {
                name: name.to_owned(),
                encoding: encoding.to_owned(),
                data: data.to_vec(),
            },
        );
        Ok(id)
    }

    /// Adds a channel; its id (1, 2, …, as the MCAP crate numbers them).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
    ) -> McapResult<u16> {
        let id =
            u16::try_from(self.channels.len() + 1).map_err(|_| mcap::McapError::TooManyChannels)?;
        self.channels.insert(
            id,
            Channel {
                schema_id,
                topic: topic.to_owned(),
                message_encoding: message_encoding.to_owned(),
            },
        );
        Ok(id)
    }

    /// Writes one message into the open chunk; a full chunk goes to the pool.
    pub fn write_to_known_channel(
        &mut self,
        header: &MessageHeader,
        payload: &[u8],
    ) -> McapResult<()> {
        let id = header.channel_id;
        let Some(channel) = self.channels.get(&id) else {
            return Err(mcap::McapError::UnknownChannel(header.sequence, id));
        };
        let open = &mut self.open;
        if open.channels.insert(id) {
            if let Some(schema) = self.schemas.get(&channel.schema_id)
                && !open.channels.iter().any(|other| {
                    *other != id
                        && self.channels.get(other).map(|c| c.schema_id) == Some(channel.schema_id)
                })
            {
                open.records
                    .extend_from_slice(&schema.record(channel.schema_id));
            }
            open.records.extend_from_slice(&channel.record(id));
        }
        let offset = open.records.len() as u64;
        push_framing(
            &mut open.records,
            op::MESSAGE,
            MESSAGE_HEADER_BYTES + payload.len() as u64,
        );
        open.records.extend_from_slice(&id.to_le_bytes());
        open.records
            .extend_from_slice(&header.sequence.to_le_bytes());
        open.records
            .extend_from_slice(&header.log_time.to_le_bytes());
        open.records
            .extend_from_slice(&header.publish_time.to_le_bytes());
        open.records.extend_from_slice(payload);
        open.indexes
            .entry(id)
            .or_default()
            .push((header.log_time, offset));
        open.bounds = Some(widen(open.bounds, header.log_time));
        self.bounds = Some(widen(self.bounds, header.log_time));
        *self.message_counts.entry(id).or_default() += 1;
        if open.records.len() as u64 >= self.chunk_size {
            self.seal()?;
        }
        Ok(())
    }

    /// Hands the open chunk, if it holds anything, to the pool, then writes
    /// what the pool has finished.
    fn seal(&mut self) -> McapResult<()> {
        if self.open.records.is_empty() {
            return Ok(());
        }
        let next = OpenChunk {
            records: self.spare.pop().unwrap_or_default(),
            ..OpenChunk::default()
        };
        let chunk = std::mem::replace(&mut self.open, next);
        let (done, result) = crossbeam_channel::bounded(1);
        let uncompressed_size = chunk.records.len() as u64;
        self.jobs
            .as_ref()
            .expect("the pool runs until the file is finished")
            .send(Job {
                records: chunk.records,
                done,
            })
            .map_err(|_| io::Error::other("the chunk compressing threads have stopped"))?;
        self.waiting.push_back(Waiting {
            done: result,
            bounds: chunk.bounds.unwrap_or((0, 0)),
            uncompressed_size,
            indexes: chunk.indexes,
        });
        while self.waiting.len() > self.max_waiting {
            self.write_oldest()?;
        }
        while self.waiting.front().is_some_and(|w| !w.done.is_empty()) {
            self.write_oldest()?;
        }
        Ok(())
    }

    /// Waits for the oldest chunk in the pool and writes it with its
    /// message indexes.
    fn write_oldest(&mut self) -> McapResult<()> {
        let Some(chunk) = self.waiting.pop_front() else {
            return Ok(());
        };
        let compressed = chunk
            .done
            .recv()
            .map_err(|_| io::Error::other("a chunk compressing thread stopped"))??;
        let start = self.out.position;
        let name = match self.compression {
            ChunkCompression::Lz4 => "lz4",
            ChunkCompression::Zstd => "zstd",
            ChunkCompression::None => "",
        };
        let mut header = Body::default();
        header
            .u64(chunk.bounds.0)
            .u64(chunk.bounds.1)
            .u64(chunk.uncompressed_size)
            .u32(compressed.uncompressed_crc)
            .string(name)
            .u64(compressed.data.len() as u64);
        let length = header.0.len() as u64 + compressed.data.len() as u64;
        let mut framing = Vec::with_capacity(FRAMING_BYTES as usize);
        push_framing(&mut framing, op::CHUNK, length);
        self.out.put(&framing)?;
        self.out.put(&header.0)?;
        self.out.put(&compressed.data)?;
        let chunk_length = self.out.position - start;
        let mut offsets = BTreeMap::new();
        let indexes_start = self.out.position;
        for (channel, entries) in &chunk.indexes {
            offsets.insert(*channel, self.out.position);
            let mut body = Body::default();
            body.u16(*channel).u32(len_u32(entries.len() * 16));
            for (time, offset) in entries {
                body.u64(*time).u64(*offset);
            }
            self.out.put(&body.record(op::MESSAGE_INDEX))?;
        }
        let index = Body::default()
            .u64(chunk.bounds.0)
            .u64(chunk.bounds.1)
            .u64(start)
            .u64(chunk_length)
            .id_map(&offsets)
            .u64(self.out.position - indexes_start)
            .string(name)
            .u64(compressed.data.len() as u64)
            .u64(chunk.uncompressed_size)
            .record(op::CHUNK_INDEX);
        self.chunk_indexes.push(index);
        self.spare.push(compressed.spare);
        Ok(())
    }

    /// Seals the open chunk and writes every chunk in the pool.
    fn drain(&mut self) -> McapResult<()> {
        self.seal()?;
        while !self.waiting.is_empty() {
            self.write_oldest()?;
        }
        Ok(())
    }

    /// Writes a metadata record after every chunk so far.
    pub fn write_metadata(&mut self, metadata: &mcap::records::Metadata) -> McapResult<()> {
        self.drain()?;
        let offset = self.out.position;
        let record = Body::default()
            .string(&metadata.name)
            .string_map(&metadata.metadata)
            .record(op::METADATA);
        self.out.put(&record)?;
        self.metadata_indexes.push(
            Body::default()
                .u64(offset)
                .u64(record.len() as u64)
                .string(&metadata.name)
                .record(op::METADATA_INDEX),
        );
        Ok(())
    }

    /// Writes an attachment after every chunk so far.
    pub fn attach(&mut self, attachment: &mcap::Attachment<'_>) -> McapResult<()> {
        self.drain()?;
        let offset = self.out.position;
        let mut body = Body::default();
        body.u64(attachment.log_time)
            .u64(attachment.create_time)
            .string(&attachment.name)
            .string(&attachment.media_type)
            .u64(attachment.data.len() as u64)
            .bytes(&attachment.data);
        let crc = crc32fast::hash(&body.0);
        body.u32(crc);
        let record = body.record(op::ATTACHMENT);
        self.out.put(&record)?;
        self.attachment_indexes.push(
            Body::default()
                .u64(offset)
                .u64(record.len() as u64)
                .u64(attachment.log_time)
                .u64(attachment.create_time)
                .u64(attachment.data.len() as u64)
                .string(&attachment.name)
                .string(&attachment.media_type)
                .record(op::ATTACHMENT_INDEX),
        );
        Ok(())
    }

    /// Seals the open chunk, writes every chunk in the pool and flushes the sink.
    pub fn flush(&mut self) -> McapResult<()> {
        self.drain()?;
        self.out.inner.flush()?;
        Ok(())
    }

    /// Writes the last chunks, the data end, the summary and the footer;
    /// stops the pool.
    pub fn finish(&mut self) -> McapResult<()> {
        self.drain()?;
        self.stop_pool();
        let data_section_crc = self.out.crc.take().map_or(0, crc32fast::Hasher::finalize);
        self.out
            .put(&Body::default().u32(data_section_crc).record(op::DATA_END))?;

        let summary_start = self.out.position;
        let mut summary = Vec::new();
        let mut offsets = Vec::new();
        let mut group = |opcode: u8, records: &mut dyn Iterator<Item = Vec<u8>>| {
            let start = summary_start + summary.len() as u64;
            let mut any = false;
            for record in records {
                summary.extend_from_slice(&record);
                any = true;
            }
            if any {
                offsets.push((opcode, start, summary_start + summary.len() as u64 - start));
            }
        };
        group(
            op::SCHEMA,
            &mut self.schemas.iter().map(|(id, s)| s.record(*id)),
        );
        group(
            op::CHANNEL,
            &mut self.channels.iter().map(|(id, c)| c.record(*id)),
        );
        let bounds = self.bounds.unwrap_or((0, 0));
        let statistics = Body::default()
            .u64(self.message_counts.values().sum())
            .u16(u16::try_from(self.schemas.len()).unwrap_or(u16::MAX))
            .u32(len_u32(self.channels.len()))
            .u32(len_u32(self.attachment_indexes.len()))
            .u32(len_u32(self.metadata_indexes.len()))
            .u32(len_u32(self.chunk_indexes.len()))
            .u64(bounds.0)
            .u64(bounds.1)
            .id_map(&self.message_counts)
            .record(op::STATISTICS);
        group(op::STATISTICS, &mut std::iter::once(statistics));
        group(op::CHUNK_INDEX, &mut self.chunk_indexes.drain(..));
        group(op::ATTACHMENT_INDEX, &mut self.attachment_indexes.drain(..));
        group(op::METADATA_INDEX, &mut self.metadata_indexes.drain(..));
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, start, length) in offsets {
            summary.extend_from_slice(
                &Body::default()
                    .u8(opcode)
                    .u64(start)
                    .u64(length)
                    .record(op::SUMMARY_OFFSET),
            );
        }
        push_framing(&mut summary, op::FOOTER, 8 + 8 + 4);
        summary.extend_from_slice(&summary_start.to_le_bytes());
        summary.extend_from_slice(&summary_offset_start.to_le_bytes());
        let summary_crc = crc32fast::hash(&summary);
        summary.extend_from_slice(&summary_crc.to_le_bytes());
        summary.extend_from_slice(mcap::MAGIC);
        self.out.put(&summary)?;
        self.out.inner.flush()?;
        Ok(())
    }

    fn stop_pool(&mut self) {
        self.jobs = None;
        for worker in self.workers.drain(..) {
            let _ = worker.join();
        }
    }

    /// The sink.
    pub fn into_inner(mut self) -> W {
        self.stop_pool();
        // `Drop` is not implemented, so the sink can be moved out.
        let Self { out, .. } = self;
        out.inner
    }
}

fn widen(bounds: Option<(u64, u64)>, time: u64) -> (u64, u64) {
    bounds.map_or((time, time), |(lo, hi)| (lo.min(time), hi.max(time)))
}

/// Compresses one chunk's records (on a pool thread).
fn compress(
    mut records: Vec<u8>,
    compression: ChunkCompression,
    crc: bool,
) -> io::Result<Compressed> {
    let uncompressed_crc = if crc { crc32fast::hash(&records) } else { 0 };
    let data = match compression {
        ChunkCompression::Lz4 => {
            let mut encoder = lz4::EncoderBuilder::new()
                .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                .build(Vec::with_capacity(records.len() / 2))?;
            encoder.write_all(&records)?;
            let (data, finished) = encoder.finish();
            finished?;
            data
        }
        ChunkCompression::Zstd => zstd::bulk::compress(&records, 0)?,
        ChunkCompression::None => records.clone(),
    };
    records.clear();
    Ok(Compressed {
        data,
        uncompressed_crc,
        spare: records,
    })
}
