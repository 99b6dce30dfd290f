//! CRC-32s of uncompressed chunks, computed beside the MCAP writer instead
//! of inside it.
//!
//! With chunk CRCs on, the MCAP crate (0.26) hashes an uncompressed chunk
//! twice on the writer's thread: once as the chunk's records and once as the
//! bytes it hands on (the latter only matters for a data-section CRC, which
//! our default leaves out). At 720p that was a tenth of the writer's time
//! (BENCHMARKS.md, "Recorder"). [`ChunkCrcs`] sits between the MCAP writer,
//! told to compute no chunk CRCs, and the file. It follows the file's
//! top-level record framing as it is written, hashes each uncompressed
//! chunk's records once (a frame-sized write on a second thread while the
//! system call copies it into the page cache), and puts the CRC into the
//! chunk's header when the MCAP writer goes back to fill that in.

use std::io::{self, Seek, SeekFrom, Write};

/// Bytes before the first record: the MCAP magic.
const MAGIC_BYTES: u64 = 8;
/// A record's opcode and length.
const FRAMING_BYTES: usize = 1 + 8;
/// The Chunk record's opcode.
const CHUNK: u8 = 0x06;
/// The length the MCAP writer gives a chunk until it knows it.
const OPEN_LENGTH: u64 = u64::MAX;
/// A chunk header up to and with its compression name's length: start and
/// end times, uncompressed size (8 each), CRC (4), the name's length (4).
const HEADER_BEFORE_NAME: usize = 8 + 8 + 8 + 4 + 4;
/// Where the CRC sits in a chunk record: after the framing, the two times
/// and the uncompressed size.
pub(super) const CRC_OFFSET: u64 = FRAMING_BYTES as u64 + 8 + 8 + 8;
/// Writes at least this long (a 720p frame is 3.7 MB) are hashed on a
/// second thread, beside the system calls that copy them.
pub const PARALLEL_HASH_BYTES: usize = 1 << 20;

/// Where the layer is in the file's record stream.
#[derive(Debug)]
enum State {
    /// Passing over `left` bytes (the magic, or a record's body).
    Skipping { left: u64 },
    /// Reading the opcode and length of the record that starts at `start`.
    Framing {
        start: u64,
        have: usize,
        bytes: [u8; FRAMING_BYTES],
    },
    /// Reading the header of the open chunk that starts at `start`.
    ChunkHeader { start: u64, bytes: Vec<u8> },
    /// In the records of the uncompressed chunk that starts at `start`.
    Records {
        start: u64,
        hasher: crc32fast::Hasher,
    },
    /// The writer has gone back to fill in a header; back at the end, a
    /// new record starts.
    Rewriting,
    /// Something this layer does not follow (a compressed chunk, a seek it
    /// did not expect): it hashes nothing more and patches nothing, and the
    /// chunks keep the writer's "not computed".
    Lost,
}

/// A writer that fills in the CRC of every uncompressed chunk the MCAP
/// writer above it writes (with its own chunk CRCs off). Disabled, it
/// passes everything through.
#[derive(Debug)]
pub struct ChunkCrcs<W> {
    inner: W,
    state: State,
    /// Where the next write goes.
    position: u64,
    /// One past the furthest byte written.
    end: u64,
    /// The CRC to put at this offset, while a chunk header is rewritten.
    patch: Option<(u64, [u8; 4])>,
    /// Chunks given a CRC so far.
    filled: u64,
}

impl<W: Write + Seek> ChunkCrcs<W> {
    /// Wraps `inner`, which must be at its start. With `enabled` false, or
    /// on a sink not at its start, nothing is hashed.
    pub fn new(mut inner: W, enabled: bool) -> io::Result<Self> {
        let position = inner.stream_position()?;
        let state = if enabled && position == 0 {
            State::Skipping { left: MAGIC_BYTES }
        } else {
            State::Lost
        };
        Ok(Self {
            inner,
            state,
            position,
            end: position,
            patch: None,
            filled: 0,
        })
    }

    /// Chunks whose CRC this layer has filled in.
    #[must_use]
    pub fn chunks_filled(&self) -> u64 {
        self.filled
    }

    /// The wrapped writer.
    pub fn into_inner(self) -> W {
        self.inner
    }

    /// Follows `bytes`, just appended at `at`, through the record framing.
    fn follow(&mut self, mut at: u64, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            match &mut self.state {
                State::Lost | State::Rewriting => return,
                State::Records { hasher, .. } => {
                    hasher.update(bytes);
                    return;
                }
                State::Skipping { left } => {
                    let n = (*left).min(bytes.len() as u64);
                    *left -= n;
                    at += n;
                    bytes = &bytes[n as usize..];
                    if *left == 0 {
                        self.state = State::Framing {
                            start: at,
                            have: 0,
                            bytes: [0; FRAMING_BYTES],
                        };
                    }
                }
                State::Framing {
                    start,
                    have,
                    bytes: framing,
                } => {
                    let n = (FRAMING_BYTES - *have).min(bytes.len());
                    framing[*have..*have + n].copy_from_slice(&bytes[..n]);
                    *have += n;
                    at += n as u64;
                    bytes = &bytes[n..];
                    if *have == FRAMING_BYTES {
                        let opcode = framing[0];
                        let length = u64::from_le_bytes(framing[1..].try_into().expect("8 bytes"));
                        self.state = if opcode == CHUNK && length == OPEN_LENGTH {
                            State::ChunkHeader {
                                start: *start,
                                bytes: Vec::with_capacity(HEADER_BEFORE_NAME + 8),
                            }
                        } else {
                            State::Skipping { left: length }
                        };
                    }
                }
                State::ChunkHeader {
                    start,
                    bytes: header,
                } => {
                    // The name's length is known once the bytes before it
                    // are in; then the name and the compressed size (8).
                    let need = if header.len() < HEADER_BEFORE_NAME {
                        HEADER_BEFORE_NAME
                    } else {
                        let name = u32::from_le_bytes(
                            header[HEADER_BEFORE_NAME - 4..HEADER_BEFORE_NAME]
                                .try_into()
                                .expect("4 bytes"),
                        );
                        HEADER_BEFORE_NAME + name as usize + 8
                    };
                    let n = (need - header.len()).min(bytes.len());
                    header.extend_from_slice(&bytes[..n]);
                    at += n as u64;
                    bytes = &bytes[n..];
                    if header.len() == need && need > HEADER_BEFORE_NAME {
                        // Only an uncompressed chunk's stored bytes are its
                        // records.
                        self.state = if need == HEADER_BEFORE_NAME + 8 {
                            State::Records {
                                start: *start,
                                hasher: crc32fast::Hasher::new(),
                            }
                        } else {
                            State::Lost
                        };
                    }
                }
            }
        }
    }

    /// Writes `buf` at the end, hashing it on a second thread meanwhile.
    fn write_hashing_beside(&mut self, buf: &[u8]) -> io::Result<()> {
        let Self { inner, state, .. } = self;
        let State::Records { hasher, .. } = state else {
            unreachable!("only called in a chunk's records")
        };
        let mut piece = crc32fast::Hasher::new();
        let written = std::thread::scope(|scope| {
            let hashing = scope.spawn(|| piece.update(buf));
            let written = inner.write_all(buf);
            hashing.join().expect("hashing does not panic");
            written
        });
        written?;
        hasher.combine(&piece);
        Ok(())
    }
}

impl<W: Write + Seek> Write for ChunkCrcs<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = if self.position < self.end {
            // Filling in a header: the CRC goes where the writer put 0.
            match self.patch {
                Some((at, crc))
                    if at < self.position + buf.len() as u64 && self.position < at + 4 =>
                {
                    let mut patched = buf.to_vec();
                    for (i, byte) in crc.iter().enumerate() {
                        if let Some(offset) = (at + i as u64).checked_sub(self.position)
                            && let Some(slot) = patched.get_mut(offset as usize)
                        {
                            *slot = *byte;
                        }
                    }
                    self.inner.write(&patched)?
                }
                _ => self.inner.write(buf)?,
            }
        } else if buf.len() >= PARALLEL_HASH_BYTES && matches!(self.state, State::Records { .. }) {
            self.write_hashing_beside(buf)?;
            buf.len()
        } else {
            let n = self.inner.write(buf)?;
            self.follow(self.position, &buf[..n]);
            n
        };
        self.position += n as u64;
        self.end = self.end.max(self.position);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Write + Seek> Seek for ChunkCrcs<W> {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        if to == SeekFrom::Current(0) {
            return Ok(self.position);
        }
        let position = self.inner.seek(to)?;
        if position < self.end && self.position == self.end {
            // Leaving the end: to fill in the header of the chunk just
            // written, whose CRC is now known.
            self.state = match std::mem::replace(&mut self.state, State::Lost) {
                State::Records { start, hasher } if start == position => {
                    self.patch = Some((start + CRC_OFFSET, hasher.finalize().to_le_bytes()));
                    self.filled += 1;
                    State::Rewriting
                }
                State::Lost => State::Lost,
                other => {
                    tracing::debug!(
                        "the MCAP writer went back to {position} while this layer was at {other:?}; no more chunk CRCs in this file"
                    );
                    State::Lost
                }
            };
        } else if position == self.end && matches!(self.state, State::Rewriting) {
            self.patch = None;
            self.state = State::Framing {
                start: position,
                have: 0,
                bytes: [0; FRAMING_BYTES],
            };
        }
        self.position = position;
        self.end = self.end.max(position);
        Ok(position)
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.position)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::*;

    /// A file of messages of `sizes` written by the MCAP crate through the
    /// layer (`enabled` or not), with the crate's own chunk CRCs or not.
    fn write(sizes: &[usize], enabled: bool, crate_crcs: bool) -> (Vec<u8>, u64) {
        let sink = ChunkCrcs::new(Cursor::new(Vec::new()), enabled).unwrap();
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(3 << 20))
            .calculate_chunk_crcs(crate_crcs)
            .calculate_data_section_crc(false)
            .create(sink)
            .unwrap();
        let schema = writer.add_schema("s", "ros2msg", b"uint8[] data").unwrap();
        let channel = writer
            .add_channel(schema, "/t", "cdr", &std::collections::BTreeMap::new())
            .unwrap();
        for (i, &size) in sizes.iter().enumerate() {
            let data: Vec<u8> = (0..size).map(|b| (b * 7 + i) as u8).collect();
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            writer.write_to_known_channel(&header, &data).unwrap();
            if i % 5 == 4 {
                writer.flush().unwrap();
            }
        }
        writer.finish().unwrap();
        let layer = writer.into_inner();
        let filled = layer.chunks_filled();
        (layer.into_inner().into_inner(), filled)
    }

    /// Every chunk's CRC as the file holds it, checked by the MCAP crate's
    /// reader against the records it reads.
    fn chunk_crcs(file: &[u8]) -> Vec<u32> {
        let mut crcs = Vec::new();
        let reader = mcap::read::LinearReader::new(file).unwrap();
        for record in reader {
            if let mcap::records::Record::Chunk { header, .. } = record.unwrap() {
                crcs.push(header.uncompressed_crc);
            }
        }
        let mut validating = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default().with_validate_chunk_crcs(true),
        );
        let mut fed = 0;
        while let Some(event) = validating.next_event() {
            if let mcap::sans_io::LinearReadEvent::ReadRequest(n) = event.unwrap() {
                let n = n.min(file.len() - fed);
                validating.insert(n).copy_from_slice(&file[fed..fed + n]);
                validating.notify_read(n);
                fed += n;
            }
        }
        crcs
    }

    #[test]
    fn every_uncompressed_chunk_gets_the_crc_of_its_records() {
        // Small messages (hashed inline), frame-sized ones (hashed beside
        // the write), chunks ended by size and by flushes.
        let sizes = [
            10,
            3 << 20,
            200,
            5,
            1 << 20,
            0,
            7 << 20,
            1,
            64 << 10,
            2,
            3,
            4,
            9,
        ];
        let (file, filled) = write(&sizes, true, false);
        let crcs = chunk_crcs(&file);
        assert!(crcs.len() >= 4, "{crcs:?}");
        assert!(crcs.iter().all(|&crc| crc != 0), "{crcs:?}");
        assert_eq!(filled, crcs.len() as u64);
        // Byte for byte the file the crate writes with its own CRCs.
        let (by_the_crate, none) = write(&sizes, false, true);
        assert_eq!(none, 0);
        assert!(file == by_the_crate, "the files differ");
        // Disabled, the layer changes nothing: no CRCs.
        let (plain, _) = write(&sizes, false, false);
        assert!(chunk_crcs(&plain).iter().all(|&crc| crc == 0));
        assert_eq!(plain.len(), file.len());
    }

    #[test]
    fn a_compressed_chunk_is_left_alone() {
        let sink = ChunkCrcs::new(Cursor::new(Vec::new()), true).unwrap();
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .calculate_chunk_crcs(false)
            .create(sink)
            .unwrap();
        let channel = writer
            .add_channel(0, "/t", "cdr", &std::collections::BTreeMap::new())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        writer.write_to_known_channel(&header, &[1; 100]).unwrap();
        writer.finish().unwrap();
        let layer = writer.into_inner();
        assert_eq!(layer.chunks_filled(), 0);
        let file = layer.into_inner().into_inner();
        assert_eq!(chunk_crcs(&file), vec![0]);
    }
}
