//! RGB frames to an H.264 video in an MP4 file at a constant frame rate.
//!
//! The frames are encoded by OpenH264 (built from its bundled source, so
//! no system codec library is needed) as constrained baseline H.264 in
//! yuv420p (BT.601, limited range, as the encoder converts and as the
//! video's colour description says), and muxed by the `mp4` crate as one
//! `avc1` track: the parameter sets in its `avcC`, every frame one sample
//! of length-prefixed NAL units, frame `k` shown at `k / fps` s exactly
//! (time scale `fps × TICKS_PER_FRAME`). Nothing is ever dropped or
//! reordered: frame skipping is off and baseline H.264 has no B-frames, so
//! decode order is presentation order.
//!
//! [`VideoWriter::start_episode`] makes the next frame a key frame, so a
//! decoder seeking to an episode's first frame finds it without decoding
//! the episode before; key frames also come every [`KEY_FRAME_SECS`]
//! seconds within an episode.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use openh264::OpenH264API;
use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, IntraFramePeriod, QpRange, RateControlMode,
    UsageType, VuiConfig,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};

use crate::error::{Error, Result};

/// Time-scale ticks per frame: the track's time scale is `fps` times this.
pub const TICKS_PER_FRAME: u32 = 512;

/// Seconds between key frames within an episode.
pub const KEY_FRAME_SECS: u32 = 2;

/// The largest side a frame may have: OpenH264 encodes up to 3840 × 2160
/// (or 2160 × 3840).
pub const MAX_SIDE: u32 = 3840;

/// The largest shorter side a frame may have.
pub const MAX_SHORT_SIDE: u32 = 2160;

/// Bits per pixel per frame the encoder is told to expect.
const BITS_PER_PIXEL: f64 = 1.0;

/// The quantiser every frame is encoded with (H.264's 0 … 51, lower is
/// closer to the source): fine enough that the video stays close to the
/// session's images.
pub const QP: u8 = 20;

/// An H.264 MP4 file being written, one RGB frame at a time.
pub struct VideoWriter {
    path: PathBuf,
    width: u32,
    height: u32,
    fps: u32,
    encoder: Encoder,
    /// The muxer, once the first frame's parameter sets are known; before
    /// that, the file.
    muxer: Muxer,
    frames: u64,
}

enum Muxer {
    Waiting(Option<BufWriter<File>>),
    Writing(Box<mp4::Mp4Writer<BufWriter<File>>>),
}

impl VideoWriter {
    /// Creates `path` for frames of `width` × `height` pixels at `fps`
    /// frames a second. Both sides must be even (yuv420p halves them) and
    /// at most [`MAX_SIDE`] × [`MAX_SHORT_SIDE`].
    ///
    /// # Errors
    /// The size or rate is not usable, the file cannot be created, or the
    /// encoder does not start.
    pub fn create(path: &Path, width: u32, height: u32, fps: u32) -> Result<Self> {
        check_size(width, height)?;
        if fps == 0 || fps > 1000 {
            return Err(Error::Config(format!(
                "a video of {fps} frames a second cannot be written; give a rate of 1 … 1000 with --fps"
            )));
        }
        let pixels = f64::from(width) * f64::from(height);
        let bitrate = (pixels * f64::from(fps) * BITS_PER_PIXEL).min(f64::from(u32::MAX)) as u32;
        let config = EncoderConfig::new()
            .usage_type(UsageType::CameraVideoRealTime)
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            // A fixed quantiser: no rate control to skip or starve frames.
            .rate_control_mode(RateControlMode::Off)
            .qp(QpRange::new(QP, QP))
            .bitrate(BitRate::from_bps(bitrate))
            .skip_frames(false)
            .intra_frame_period(IntraFramePeriod::from_num_frames(fps * KEY_FRAME_SECS))
            .vui(VuiConfig::bt601())
            .num_threads(1);
        let encoder =
            Encoder::with_api_config(OpenH264API::from_source(), config).map_err(|e| {
                Error::Encode {
                    frame: 0,
                    problem: format!("the encoder did not start: {e}"),
                    path: path.to_owned(),
                }
            })?;
        let file = File::create(path).map_err(|e| Error::io("creating the video", path, e))?;
        Ok(Self {
            path: path.to_owned(),
            width,
            height,
            fps,
            encoder,
            muxer: Muxer::Waiting(Some(BufWriter::new(file))),
            frames: 0,
        })
    }

    /// Makes the next frame a key frame (call it before an episode's first
    /// frame).
    pub fn start_episode(&mut self) {
        // The first frame is a key frame anyway, and the encoder starts
        // with it: asking before then is not possible.
        if self.frames > 0 {
            self.encoder.force_intra_frame();
        }
    }

    /// The frames written so far.
    #[must_use]
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Encodes one frame: `rgb` holds `width × height` pixels, three bytes
    /// each, row by row.
    ///
    /// # Errors
    /// The frame has another size, or encoding or writing fails.
    pub fn push(&mut self, rgb: &[u8]) -> Result<()> {
        let expected = self.width as usize * self.height as usize * 3;
        if rgb.len() != expected {
            return Err(Error::Encode {
                frame: self.frames,
                problem: format!(
                    "the frame holds {} bytes, not the {expected} of {} × {} RGB pixels",
                    rgb.len(),
                    self.width,
                    self.height
                ),
                path: self.path.clone(),
            });
        }
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(
            rgb,
            (self.width as usize, self.height as usize),
        ));
        let frame = self.frames;
        let encoded = self
            .encoder
            .encode(&yuv)
            .map_err(|e| Error::Encode {
                frame,
                problem: e.to_string(),
                path: self.path.clone(),
            })?
            .to_vec();
        let access_unit = AccessUnit::parse(&encoded);
        if access_unit.sample.is_empty() {
            return Err(Error::Encode {
                frame,
                problem: "the encoder returned no picture for it".to_owned(),
                path: self.path.clone(),
            });
        }
        if let Muxer::Waiting(file) = &mut self.muxer {
            let (Some(sps), Some(pps)) = (&access_unit.sps, &access_unit.pps) else {
                return Err(Error::Encode {
                    frame,
                    problem: "the first frame came without its parameter sets (SPS and PPS)"
                        .to_owned(),
                    path: self.path.clone(),
                });
            };
            let file = file.take().ok_or_else(|| Error::Mp4 {
                problem: "an earlier frame failed to start the file".to_owned(),
                path: self.path.clone(),
            })?;
            self.muxer = Muxer::Writing(Box::new(self.start_mp4(file, sps, pps)?));
        }
        let Muxer::Writing(writer) = &mut self.muxer else {
            unreachable!("the muxer was started above");
        };
        let sample = mp4::Mp4Sample {
            start_time: frame * u64::from(TICKS_PER_FRAME),
            duration: TICKS_PER_FRAME,
            rendering_offset: 0,
            is_sync: access_unit.key_frame,
            bytes: access_unit.sample.into(),
        };
        writer
            .write_sample(1, &sample)
            .map_err(|e| self.mp4_error(&e))?;
        self.frames += 1;
        Ok(())
    }

    fn start_mp4(
        &self,
        file: BufWriter<File>,
        sps: &[u8],
        pps: &[u8],
    ) -> Result<mp4::Mp4Writer<BufWriter<File>>> {
        let brand = |b: &[u8; 4]| mp4::FourCC::from(*b);
        let config = mp4::Mp4Config {
            major_brand: brand(b"isom"),
            minor_version: 512,
            compatible_brands: vec![
                brand(b"isom"),
                brand(b"iso2"),
                brand(b"avc1"),
                brand(b"mp41"),
            ],
            timescale: self.fps * TICKS_PER_FRAME,
        };
        let mut writer =
            mp4::Mp4Writer::write_start(file, &config).map_err(|e| self.mp4_error(&e))?;
        let side = |v: u32| u16::try_from(v).expect("sides are checked against MAX_SIDE");
        writer
            .add_track(&mp4::TrackConfig {
                track_type: mp4::TrackType::Video,
                timescale: self.fps * TICKS_PER_FRAME,
                language: "und".to_owned(),
                media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
                    width: side(self.width),
                    height: side(self.height),
                    seq_param_set: sps.to_vec(),
                    pic_param_set: pps.to_vec(),
                }),
            })
            .map_err(|e| self.mp4_error(&e))?;
        Ok(writer)
    }

    fn mp4_error(&self, e: &mp4::Error) -> Error {
        Error::Mp4 {
            problem: e.to_string(),
            path: self.path.clone(),
        }
    }

    /// Writes the MP4 index and closes the file; returns the frames
    /// written.
    ///
    /// # Errors
    /// No frame was written, or writing fails.
    pub fn finish(self) -> Result<u64> {
        let Muxer::Writing(mut writer) = self.muxer else {
            return Err(Error::Mp4 {
                problem: "a video needs at least one frame".to_owned(),
                path: self.path,
            });
        };
        writer.write_end().map_err(|e| Error::Mp4 {
            problem: e.to_string(),
            path: self.path.clone(),
        })?;
        let file = writer
            .into_writer()
            .into_inner()
            .map_err(|e| Error::io("writing the video", &self.path, e.into_error()))?;
        file.sync_all()
            .map_err(|e| Error::io("writing the video", &self.path, e))?;
        Ok(self.frames)
    }
}

/// Refuses frame sizes the video cannot hold.
///
/// # Errors
/// A side is odd or zero, or the frame is over [`MAX_SIDE`] × [`MAX_SHORT_SIDE`].
pub fn check_size(width: u32, height: u32) -> Result<()> {
    if width == 0
        || height == 0
        || width.max(height) > MAX_SIDE
        || width.min(height) > MAX_SHORT_SIDE
    {
        return Err(Error::Config(format!(
            "images of {width} × {height} pixels cannot be stored as H.264 video: each side must be at least 2, and the frame at most {MAX_SIDE} × {MAX_SHORT_SIDE}"
        )));
    }
    if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
        return Err(Error::Config(format!(
            "images of {width} × {height} pixels cannot be stored as yuv420p H.264 video, which needs even sides; record (or import) at an even resolution"
        )));
    }
    Ok(())
}

/// One encoded frame, split into what the MP4 track keeps apart.
#[derive(Debug, Default, PartialEq, Eq)]
struct AccessUnit {
    /// The sequence parameter set, when the frame carried one.
    sps: Option<Vec<u8>>,
    /// The picture parameter set, when the frame carried one.
    pps: Option<Vec<u8>>,
    /// The frame's other NAL units, each after its 4-byte big-endian length.
    sample: Vec<u8>,
    /// Whether it holds an IDR slice.
    key_frame: bool,
}

impl AccessUnit {
    /// Splits an Annex B byte stream (NAL units after `00 00 01` or
    /// `00 00 00 01` start codes).
    fn parse(annex_b: &[u8]) -> Self {
        let mut unit = Self::default();
        for nal in annex_b_units(annex_b) {
            let Some(&first) = nal.first() else { continue };
            match first & 0x1f {
                7 => {
                    unit.sps.get_or_insert_with(|| nal.to_vec());
                }
                8 => {
                    unit.pps.get_or_insert_with(|| nal.to_vec());
                }
                // Access unit delimiters carry nothing a container needs.
                9 => {}
                kind => {
                    unit.key_frame |= kind == 5;
                    let len = u32::try_from(nal.len()).expect("an encoded frame is under 4 GiB");
                    unit.sample.extend_from_slice(&len.to_be_bytes());
                    unit.sample.extend_from_slice(nal);
                }
            }
        }
        unit
    }
}

/// The NAL units of an Annex B stream, start codes and the zero bytes
/// before them left out.
fn annex_b_units(stream: &[u8]) -> Vec<&[u8]> {
    // Where each unit starts: just after a `00 00 01`.
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 2 < stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut units = Vec::with_capacity(starts.len());
    for (n, &start) in starts.iter().enumerate() {
        let end = starts.get(n + 1).map_or(stream.len(), |&next| next - 3);
        let mut unit = &stream[start..end.max(start)];
        // A 4-byte start code's leading zero belongs to no unit.
        while let [rest @ .., 0] = unit {
            unit = rest;
        }
        units.push(unit);
    }
    units
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn annex_b_streams_split_into_their_units() {
        let stream = [
            0, 0, 0, 1, 0x67, 1, 2, // SPS
            0, 0, 1, 0x68, 3, // PPS
            0, 0, 0, 1, 0x65, 4, 5, 6, // IDR slice
        ];
        let units = annex_b_units(&stream);
        assert_eq!(units, vec![&[0x67, 1, 2][..], &[0x68, 3], &[0x65, 4, 5, 6]]);
        let unit = AccessUnit::parse(&stream);
        assert_eq!(unit.sps.as_deref(), Some(&[0x67, 1, 2][..]));
        assert_eq!(unit.pps.as_deref(), Some(&[0x68, 3][..]));
        assert!(unit.key_frame);
        assert_eq!(unit.sample, vec![0, 0, 0, 4, 0x65, 4, 5, 6]);
        // A P slice alone is no key frame.
        let unit = AccessUnit::parse(&[0, 0, 1, 0x41, 9]);
        assert!(!unit.key_frame);
        assert_eq!(unit.sample, vec![0, 0, 0, 2, 0x41, 9]);
        assert!(AccessUnit::parse(&[]).sample.is_empty());
    }

    #[test]
    fn odd_and_empty_sizes_are_refused() {
        assert!(check_size(160, 90).is_ok());
        for (w, h) in [
            (161, 90),
            (160, 91),
            (0, 90),
            (160, 0),
            (MAX_SIDE + 2, 90),
            (2162, 2162),
        ] {
            let message = check_size(w, h).unwrap_err().to_string();
            assert!(message.contains(&format!("{w} × {h}")), "{message}");
        }
    }

    #[test]
    fn frames_become_an_mp4_with_one_sample_each() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.mp4");
        let (w, h, fps) = (64u32, 48u32, 15u32);
        let mut video = VideoWriter::create(&path, w, h, fps).unwrap();
        for episode in 0..2u8 {
            video.start_episode();
            for k in 0..5u8 {
                let rgb: Vec<u8> = (0..w * h)
                    .flat_map(|i| [(i % w) as u8 * 4, k * 40, episode * 100])
                    .collect();
                video.push(&rgb).unwrap();
            }
        }
        let too_short = video.push(&[0; 3]).unwrap_err().to_string();
        assert!(too_short.contains("64 × 48"), "{too_short}");
        assert_eq!(video.finish().unwrap(), 10);

        // Read back with the same crate's reader: ten samples, one per
        // 1/fps, the two episode starts key frames.
        let file = File::open(&path).unwrap();
        let size = file.metadata().unwrap().len();
        let mut reader = mp4::Mp4Reader::read_header(std::io::BufReader::new(file), size).unwrap();
        let track = reader.tracks().get(&1).unwrap();
        assert_eq!((track.width(), track.height()), (64, 48));
        assert_eq!(track.sample_count(), 10);
        assert_eq!(track.timescale(), fps * TICKS_PER_FRAME);
        for i in 1..=10u32 {
            let sample = reader.read_sample(1, i).unwrap().unwrap();
            assert_eq!(
                sample.start_time,
                u64::from(i - 1) * u64::from(TICKS_PER_FRAME)
            );
            assert_eq!(sample.is_sync, i == 1 || i == 6, "sample {i}");
        }
    }

    #[test]
    fn a_video_without_frames_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.mp4");
        let video = VideoWriter::create(&path, 16, 16, 15).unwrap();
        assert!(
            video
                .finish()
                .unwrap_err()
                .to_string()
                .contains("at least one frame")
        );
    }
}
