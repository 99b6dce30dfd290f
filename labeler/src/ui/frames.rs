//! Frames decoded ahead of the cursor on a background thread, kept in a
//! bounded cache, so stepping through a session never waits on the disk.
//!
//! The `frame-decoder` thread reads images through the file's chunk index
//! (a run of frames at a time, so a chunk is decompressed once for all the
//! frames it holds) and hands them back over a channel; the window asks for
//! what it shows and what comes next in the direction it is moving.

use std::collections::{HashMap, HashSet, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use selfsense_recorder::ros2msg::sensor_msgs::ImageMessage;

use crate::error::{Error, Result};

/// A decoded frame, RGBA.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width × height` RGBA pixels.
    pub rgba: Vec<u8>,
}

struct Request {
    /// Sample indexes wanted, ascending.
    samples: Vec<usize>,
}

type Decoded = (usize, std::result::Result<Arc<Frame>, String>);

/// The cache and its decoder thread.
pub struct FrameCache {
    requests: Sender<Request>,
    decoded: Receiver<Decoded>,
    frames: HashMap<usize, Arc<Frame>>,
    failures: HashMap<usize, String>,
    /// Oldest first, for eviction.
    order: VecDeque<usize>,
    in_flight: HashSet<usize>,
    capacity: usize,
    /// Frames asked for in one run.
    run: usize,
    samples: usize,
}

impl FrameCache {
    /// Starts the decoder for the images of `topic` in `session`; `log_times`
    /// are the samples' image log times. `wake` is called after each frame
    /// (the window asks for a repaint).
    pub fn start(
        session: &Path,
        topic: &str,
        log_times: Vec<u64>,
        capacity: usize,
        wake: impl Fn() + Send + 'static,
    ) -> Result<Self> {
        let summary = selfsense_recorder::session::read_summary(session)?.ok_or_else(|| {
            Error::Unlabellable {
                problem: "the file has no index (it was not finished cleanly); run `selfsense recover` on it and review the recovered file".to_owned(),
                path: session.to_owned(),
            }
        })?;
        let samples = log_times.len();
        let (requests, request_rx) = crossbeam_channel::unbounded::<Request>();
        let (decoded_tx, decoded) = crossbeam_channel::unbounded::<Decoded>();
        let file = File::open(session).map_err(|e| Error::io("opening the session", session, e))?;
        let file_len = file
            .metadata()
            .map_err(|e| Error::io("reading the session's size", session, e))?
            .len();
        let decoder = Decoder {
            path: session.to_owned(),
            file,
            file_len,
            summary,
            topic: topic.to_owned(),
            log_times,
        };
        std::thread::Builder::new()
            .name("frame-decoder".to_owned())
            .spawn(move || decoder.serve(&request_rx, &decoded_tx, &wake))
            .map_err(|e| Error::io("starting the frame decoder", session, e))?;
        Ok(Self {
            requests,
            decoded,
            frames: HashMap::new(),
            failures: HashMap::new(),
            order: VecDeque::new(),
            in_flight: HashSet::new(),
            capacity: capacity.max(8),
            run: 8,
            samples,
        })
    }

    /// Takes in what the decoder finished.
    pub fn poll(&mut self) {
        while let Ok((i, frame)) = self.decoded.try_recv() {
            self.in_flight.remove(&i);
            match frame {
                Ok(frame) => {
                    if self.frames.insert(i, frame).is_none() {
                        self.order.push_back(i);
                    }
                }
                Err(e) => {
                    self.failures.insert(i, e);
                }
            }
        }
    }

    /// Frame `i`, when decoded.
    #[must_use]
    pub fn get(&self, i: usize) -> Option<&Arc<Frame>> {
        self.frames.get(&i)
    }

    /// Why frame `i` could not be decoded.
    #[must_use]
    pub fn failure(&self, i: usize) -> Option<&str> {
        self.failures.get(&i).map(String::as_str)
    }

    /// Asks for frame `i` and the run after it in `direction` (+1 or -1);
    /// evicts the frames furthest from `i` beyond the capacity.
    pub fn want(&mut self, i: usize, direction: isize) {
        if self.samples == 0 {
            return;
        }
        let step = if direction < 0 { -1 } else { 1 };
        let mut wanted: Vec<usize> = (0..self.run * 2)
            .map(|k| i as isize + step * k as isize)
            .filter(|&k| k >= 0 && (k as usize) < self.samples)
            .map(|k| k as usize)
            .filter(|k| {
                !self.frames.contains_key(k)
                    && !self.in_flight.contains(k)
                    && !self.failures.contains_key(k)
            })
            .collect();
        // Ask only when the frame or the first half of the run is missing,
        // so requests come a run at a time.
        if wanted.len() >= self.run || wanted.first() == Some(&i) {
            wanted.sort_unstable();
            self.in_flight.extend(wanted.iter().copied());
            let _ = self.requests.send(Request { samples: wanted });
        }
        while self.order.len() > self.capacity {
            // Evict the frame furthest from where the window is.
            let Some((at, _)) = self
                .order
                .iter()
                .enumerate()
                .max_by_key(|(_, k)| k.abs_diff(i))
            else {
                break;
            };
            if let Some(k) = self.order.remove(at) {
                self.frames.remove(&k);
            }
        }
    }

    /// Frames held now.
    #[must_use]
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether none is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

struct Decoder {
    path: PathBuf,
    file: File,
    /// The file's size: no chunk the index names may end past it.
    file_len: u64,
    summary: mcap::Summary,
    topic: String,
    log_times: Vec<u64>,
}

impl Decoder {
    fn serve(mut self, requests: &Receiver<Request>, out: &Sender<Decoded>, wake: &dyn Fn()) {
        while let Ok(request) = requests.recv() {
            let result = self.read(&request.samples);
            match result {
                Ok(frames) => {
                    for (i, frame) in frames {
                        if out.send((i, frame)).is_err() {
                            return;
                        }
                    }
                }
                Err(e) => {
                    for &i in &request.samples {
                        if out.send((i, Err(e.to_string()))).is_err() {
                            return;
                        }
                    }
                }
            }
            wake();
        }
    }

    /// Reads the images of `samples` (ascending) in one pass over the chunks
    /// their log times fall in.
    fn read(&mut self, samples: &[usize]) -> Result<Vec<Decoded>> {
        let (Some(&first), Some(&last)) = (samples.first(), samples.last()) else {
            return Ok(Vec::new());
        };
        let by_time: HashMap<u64, usize> =
            samples.iter().map(|&i| (self.log_times[i], i)).collect();
        let start = self.log_times[first].min(self.log_times[last]);
        let end = self.log_times[first].max(self.log_times[last]);
        let options = IndexedReaderOptions::new()
            .include_topics([self.topic.clone()])
            .starting_at(start)
            .ending_before(end.saturating_add(1))
            .with_record_length_limit(selfsense_recorder::session::MAX_RECORD_BYTES as usize);
        let mcap_error = |e: mcap::McapError| Error::Unlabellable {
            problem: format!("reading its images: {e}"),
            path: self.path.clone(),
        };
        let mut reader =
            IndexedReader::new_with_options(&self.summary, options).map_err(mcap_error)?;
        let mut buffer = Vec::new();
        let mut out = Vec::with_capacity(samples.len());
        while let Some(event) = reader.next_event() {
            match event.map_err(mcap_error)? {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    // The index's offset and length come from the file: the
                    // chunk they name must lie inside it.
                    let chunk = self
                        .summary
                        .chunk_indexes
                        .iter()
                        .find(|c| c.compressed_data_offset().ok() == Some(offset))
                        .filter(|_| {
                            offset
                                .checked_add(length as u64)
                                .is_some_and(|end| end <= self.file_len)
                        })
                        .cloned()
                        .ok_or_else(|| Error::Unlabellable {
                            problem: format!(
                                "its chunk index names {length} bytes at byte {offset}, outside the file (the file is damaged; `selfsense recover` rebuilds it)"
                            ),
                            path: self.path.clone(),
                        })?;
                    self.file
                        .seek(SeekFrom::Start(offset))
                        .and_then(|_| {
                            buffer.resize(length, 0);
                            self.file.read_exact(&mut buffer)
                        })
                        .map_err(|e| Error::io("reading an image chunk", &self.path, e))?;
                    selfsense_recorder::session::verify_chunk_data(
                        &mut self.file,
                        &self.path,
                        &chunk,
                        &buffer,
                    )?;
                    reader
                        .insert_chunk_record_data(offset, &buffer)
                        .map_err(mcap_error)?;
                }
                IndexedReadEvent::Message { header, data } => {
                    let Some(&i) = by_time.get(&header.log_time) else {
                        continue;
                    };
                    let schema = self
                        .summary
                        .channels
                        .get(&header.channel_id)
                        .and_then(|c| c.schema.as_ref())
                        .map_or("", |s| s.name.as_str());
                    out.push((i, decode(schema, data).map(Arc::new)));
                }
            }
        }
        for &i in samples {
            if !out.iter().any(|(k, _)| *k == i) {
                out.push((i, Err("the image is not in the file".to_owned())));
            }
        }
        Ok(out)
    }
}

/// Decodes an image message (raw in any encoding, or JPEG/PNG) to RGBA,
/// by the recorder's one rule.
fn decode(schema: &str, data: &[u8]) -> std::result::Result<Frame, String> {
    let image = ImageMessage::from_cdr(schema, data).map_err(|e| e.to_string())?;
    let rows = image.rows().map_err(|e| e.to_string())?;
    Ok(Frame {
        width: rows.width() as usize,
        height: rows.height() as usize,
        rgba: rows.to_rgba8(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use selfsense_recorder::ros2msg::sensor_msgs::CompressedImage;
    use selfsense_recorder::ros2msg::{Image, RosMessage};

    #[test]
    fn raw_and_compressed_frames_decode_to_rgba() {
        let raw = Image {
            width: 2,
            height: 1,
            encoding: "bgr8".into(),
            step: 6,
            data: vec![1, 2, 3, 4, 5, 6],
            ..Image::default()
        };
        let frame = decode(Image::TYPE_NAME, &raw.to_cdr()).unwrap();
        assert_eq!((frame.width, frame.height), (2, 1));
        assert_eq!(frame.rgba, [3, 2, 1, 255, 6, 5, 4, 255]);

        let mut png = std::io::Cursor::new(Vec::new());
        image::RgbImage::from_raw(2, 1, vec![3, 2, 1, 6, 5, 4])
            .unwrap()
            .write_to(&mut png, image::ImageFormat::Png)
            .unwrap();
        let compressed = CompressedImage {
            format: "png".into(),
            data: png.into_inner(),
            ..CompressedImage::default()
        };
        let frame = decode(CompressedImage::TYPE_NAME, &compressed.to_cdr()).unwrap();
        assert_eq!(frame.rgba, [3, 2, 1, 255, 6, 5, 4, 255]);

        let broken = CompressedImage {
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 1],
            ..CompressedImage::default()
        };
        let err = decode(CompressedImage::TYPE_NAME, &broken.to_cdr()).unwrap_err();
        assert!(err.contains("\"jpeg\" data"), "{err}");
        let err = decode("sensor_msgs/msg/JointState", &[]).unwrap_err();
        assert!(err.contains("not an image type"), "{err}");
    }
}
