//! Rebuilding a valid session file from a damaged one (a recording that
//! was killed, or cut short by a full disk).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result};
use crate::session::{SessionReader, read_layout};
use crate::topics;

/// What `recover` found and wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// Messages copied into the output.
    pub messages: u64,
    /// Channels found.
    pub channels: usize,
    /// Metadata records copied (the session description among them).
    pub metadata: usize,
    /// Whether the input had its footer (it was closed properly).
    pub input_was_complete: bool,
    /// Whether part of the input could not be read (a torn chunk, garbage):
    /// what it held is lost.
    pub lost_data: bool,
    /// Where reading stopped, when it stopped on an error.
    pub stopped_at: Option<String>,
}

/// Copies every readable schema, channel, message and metadata record of
/// `broken` into a new, finished `out`, then reads `out` back to check it.
pub fn recover(broken: &Path, out: &Path) -> Result<RecoverReport> {
    if broken == out {
        return Err(Error::InvalidArgument(
            "recover writes a new file: give an output path other than the input".to_owned(),
        ));
    }
    let input = File::open(broken).map_err(|e| Error::io("opening the damaged file", broken, e))?;
    let mut input = BufReader::with_capacity(1 << 20, input);
    let output = crate::session::create_new(out, "creating the recovered file")?;
    let mut writer = mcap::WriteOptions::new()
        .profile(topics::ROS2_PROFILE)
        .library(concat!("selfsense ", env!("CARGO_PKG_VERSION"), " recover"))
        .compression(None)
        .create(BufWriter::with_capacity(1 << 20, output))
        .map_err(|e| Error::mcap("starting the recovered file", out, e))?;

    let mut linear = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true),
    );
    let mut schemas: HashMap<u16, u16> = HashMap::new();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    let mut report = RecoverReport {
        messages: 0,
        channels: 0,
        metadata: 0,
        input_was_complete: false,
        lost_data: false,
        stopped_at: None,
    };
    let mut offset: u64 = 0;
    'read: while let Some(event) = linear.next_event() {
        let event = match event {
            Ok(event) => event,
            Err(e) => {
                report.lost_data = true;
                report.stopped_at = Some(format!("{e} (after {offset} bytes)"));
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let read = input
                    .read(linear.insert(n))
                    .map_err(|e| Error::io("reading the damaged file", broken, e))?;
                offset += read as u64;
                linear.notify_read(read);
            }
            LinearReadEvent::Record { data, opcode } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        report.lost_data = true;
                        report.stopped_at = Some(format!("{e} (after {offset} bytes)"));
                        break;
                    }
                };
                let failed = |e| Error::mcap("writing the recovered file", out, e);
                match record {
                    Record::Schema { header, data } => {
                        if let std::collections::hash_map::Entry::Vacant(slot) =
                            schemas.entry(header.id)
                        {
                            slot.insert(
                                writer
                                    .add_schema(&header.name, &header.encoding, &data)
                                    .map_err(failed)?,
                            );
                        }
                    }
                    Record::Channel(c) => {
                        let schema = if c.schema_id == 0 {
                            0
                        } else {
                            schemas.get(&c.schema_id).copied().unwrap_or(0)
                        };
                        if let std::collections::hash_map::Entry::Vacant(slot) =
                            channels.entry(c.id)
                        {
                            slot.insert(
                                writer
                                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                                    .map_err(failed)?,
                            );
                        }
                    }
                    Record::Message { header, data } => {
                        let Some(&channel_id) = channels.get(&header.channel_id) else {
                            report.lost_data = true;
                            continue;
                        };
                        writer
                            .write_to_known_channel(
                                &MessageHeader {
                                    channel_id,
                                    ..header
                                },
                                &data,
                            )
                            .map_err(failed)?;
                        report.messages += 1;
                    }
                    Record::Metadata(m) => {
                        writer.write_metadata(&m).map_err(failed)?;
                        report.metadata += 1;
                    }
                    Record::DataEnd(_) | Record::Footer(_) => {
                        report.input_was_complete = true;
                        break 'read;
                    }
                    _ => {}
                }
            }
        }
    }
    report.channels = channels.len();
    writer
        .write_metadata(&Metadata {
            name: "selfsense.recovery".to_owned(),
            metadata: BTreeMap::from([
                ("source".to_owned(), broken.display().to_string()),
                ("messages".to_owned(), report.messages.to_string()),
                ("lost_data".to_owned(), report.lost_data.to_string()),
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
