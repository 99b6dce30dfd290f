//! The session file as the MCAP writer sees it: buffered writes and, a
//! window behind them, the written bytes pushed to the disk and dropped
//! from the page cache.
//!
//! A recorder writes gigabytes it will not read back soon. Left to the page
//! cache, every written byte takes a page of free memory until writeback
//! catches up and the kernel reclaims it: the cache grows by the stream's
//! rate (13 GB a minute of 720p at 60 fps), writeback starts late and all at
//! once, and on a virtual machine that returns free memory to its host
//! (Firecracker, QEMU with free-page reporting) every new page also costs a
//! fault in the host — measured here, about 290 MB/s for whoever writes.
//! [`StreamingFile`] instead starts writeback of each window as soon as it
//! is written and, two windows later, waits for it and drops it from the
//! cache, so the file's pages are recycled while they are still warm and the
//! data reaches the disk within three windows. (`selfsense bench record`
//! measures it; BENCHMARKS.md, "Recorder".)

use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};

/// Bytes a window holds: at 221 MB/s (720p `bgra8` at 60 fps) about 13
/// windows a second.
pub const DEFAULT_WINDOW_BYTES: u64 = 16 << 20;

/// Windows handed to the disk and not yet waited for: the writer waits for
/// the oldest only when a third is handed over, so the disk works while the
/// writer fills the next (at most three windows, 48 MiB by default, of the
/// file in the page cache). Against one in flight the difference was within
/// the spread of `selfsense bench record` on the 2-vCPU test machine.
const WINDOWS_IN_FLIGHT: usize = 2;

/// A file written front to back (with short seeks back, as the MCAP writer
/// makes to fill in a chunk's header) whose bytes go to the disk a window
/// behind the writer.
pub struct StreamingFile {
    file: BufWriter<File>,
    /// Where the next write goes.
    position: u64,
    /// One past the furthest byte written.
    end: u64,
    /// Bytes before this have been handed to the disk.
    submitted: u64,
    /// Ends of the windows handed to the disk and not yet released, oldest first.
    in_flight: std::collections::VecDeque<u64>,
    /// Bytes before this are on the disk and out of the page cache.
    released: u64,
    /// Whether the writer has ever gone back to fill something in; until
    /// then the file is written front to back and each window goes to the
    /// disk as soon as it is full.
    sought_back: bool,
    /// `None`: the page cache is left to itself (not Linux, a window of 0,
    /// or a file system that does not take the requests).
    window: Option<u64>,
}

impl StreamingFile {
    /// Wraps `file`, which is written from its start. A `window_bytes` of 0
    /// leaves the page cache alone.
    #[must_use]
    pub fn new(file: File, window_bytes: u64) -> Self {
        let window = (cfg!(target_os = "linux") && window_bytes > 0).then_some(window_bytes);
        Self {
            file: BufWriter::with_capacity(1 << 20, file),
            position: 0,
            end: 0,
            submitted: 0,
            in_flight: std::collections::VecDeque::new(),
            released: 0,
            sought_back: false,
            window,
        }
    }

    /// The bytes of the file that may still be in the page cache: the
    /// windows in flight and the one being written, when streaming.
    #[must_use]
    pub fn cached_bytes(&self) -> u64 {
        self.end - self.released
    }

    /// Whether written bytes are pushed to the disk and dropped from the cache.
    #[must_use]
    pub fn is_streaming(&self) -> bool {
        self.window.is_some()
    }

    /// The file, with everything written flushed to it.
    pub fn into_file(self) -> io::Result<File> {
        self.file
            .into_inner()
            .map_err(io::IntoInnerError::into_error)
    }

    fn stream_out(&mut self) -> io::Result<()> {
        self.file.flush()?;
        let end = self.end;
        let mut result =
            writeback::start(self.file.get_ref(), self.submitted, end - self.submitted);
        if result.is_ok() {
            self.submitted = end;
            self.in_flight.push_back(end);
            while result.is_ok() && self.in_flight.len() > WINDOWS_IN_FLIGHT {
                let upto = self
                    .in_flight
                    .pop_front()
                    .expect("more than one window in flight");
                result = writeback::finish_and_drop(
                    self.file.get_ref(),
                    self.released,
                    upto - self.released,
                );
                if result.is_ok() {
                    self.released = upto;
                }
            }
        }
        match result {
            Ok(()) => Ok(()),
            Err(e) if writeback::is_unsupported(&e) => {
                tracing::debug!(
                    "the file system does not take writeback requests ({e}); leaving the page cache alone"
                );
                self.window = None;
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Hands a window to the disk once `end - submitted` reaches `window`
    /// times `factor`.
    fn stream_out_after(&mut self, factor: u64) -> io::Result<()> {
        if let Some(window) = self.window
            && self.end - self.submitted >= window.saturating_mul(factor)
        {
            self.stream_out()?;
        }
        Ok(())
    }
}

impl Write for StreamingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.position += n as u64;
        self.end = self.end.max(self.position);
        // Once the writer goes back to fill in headers, a window goes when it
        // returns to the end (see `seek`), and only a writer that stays away
        // longer streams anyway, later; one that has never gone back writes
        // front to back, and each window goes as soon as it is full.
        let factor = if self.sought_back {
            WINDOWS_WITHOUT_SEEKS
        } else {
            1
        };
        self.stream_out_after(factor)?;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

/// Windows written without a return to the end, by a writer that goes back
/// to fill in headers, before one is handed to the disk anyway.
const WINDOWS_WITHOUT_SEEKS: u64 = 2;

impl Seek for StreamingFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        // The MCAP writer asks where it is before every record; answered
        // here, without flushing the buffer and a system call each time.
        if to == SeekFrom::Current(0) {
            return Ok(self.position);
        }
        let back_at_end = self.position < self.end;
        self.position = self.file.seek(to)?;
        self.sought_back |= self.position < self.end;
        self.end = self.end.max(self.position);
        // Back at the end after filling in a chunk's header: everything
        // before it is final, so this is when a window goes to the disk (a
        // page handed over earlier would be written twice, the second time
        // while the writer waits).
        if back_at_end && self.position == self.end {
            self.stream_out_after(1)?;
        }
        Ok(self.position)
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.position)
    }
}

#[cfg(target_os = "linux")]
mod writeback {
    use std::fs::File;
    use std::io;
    use std::os::fd::AsRawFd as _;

    /// Starts writeback of `len` bytes from `offset`, without waiting.
    pub(super) fn start(file: &File, offset: u64, len: u64) -> io::Result<()> {
        sync_range(file, offset, len, libc::SYNC_FILE_RANGE_WRITE)
    }

    /// Waits until `len` bytes from `offset` are on the disk, then drops
    /// them from the page cache.
    pub(super) fn finish_and_drop(file: &File, offset: u64, len: u64) -> io::Result<()> {
        // A length of 0 means "to the end of the file" to both calls.
        let Some(len) = std::num::NonZeroU64::new(len) else {
            return Ok(());
        };
        sync_range(
            file,
            offset,
            len.get(),
            libc::SYNC_FILE_RANGE_WAIT_BEFORE
                | libc::SYNC_FILE_RANGE_WRITE
                | libc::SYNC_FILE_RANGE_WAIT_AFTER,
        )?;
        rustix::fs::fadvise(file, offset, Some(len), rustix::fs::Advice::DontNeed)
            .map_err(io::Error::from)
    }

    fn sync_range(file: &File, offset: u64, len: u64, flags: libc::c_uint) -> io::Result<()> {
        let offset = libc::off64_t::try_from(offset).map_err(io::Error::other)?;
        let len = libc::off64_t::try_from(len).map_err(io::Error::other)?;
        #[allow(
            unsafe_code,
            reason = "sync_file_range has no safe wrapper in rustix or std"
        )]
        // SAFETY: the call takes a file descriptor, which `file` keeps open
        // for its duration, and three integers; it touches no memory of ours.
        let rc = unsafe { libc::sync_file_range(file.as_raw_fd(), offset, len, flags) };
        if rc == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    /// The file system or the kind of file does not take the request (a
    /// pipe, some network file systems): not an error of the data.
    pub(super) fn is_unsupported(e: &io::Error) -> bool {
        matches!(
            e.raw_os_error(),
            Some(libc::EINVAL | libc::ESPIPE | libc::ENOSYS | libc::EOPNOTSUPP)
        )
    }
}

#[cfg(not(target_os = "linux"))]
mod writeback {
    use std::fs::File;
    use std::io;

    pub(super) fn start(_: &File, _: u64, _: u64) -> io::Result<()> {
        Ok(())
    }

    pub(super) fn finish_and_drop(_: &File, _: u64, _: u64) -> io::Result<()> {
        Ok(())
    }

    pub(super) fn is_unsupported(_: &io::Error) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use std::io::Read as _;

    use super::*;

    #[test]
    fn writes_seeks_back_and_reads_back_what_a_plain_file_would_hold() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("streamed.bin");
        let mut out = StreamingFile::new(File::create(&path).unwrap(), 4096);
        let mut expected = Vec::new();
        for i in 0..50u8 {
            let block = vec![i; 1000 + usize::from(i) * 37];
            out.write_all(&block).unwrap();
            expected.extend_from_slice(&block);
            assert_eq!(out.stream_position().unwrap(), expected.len() as u64);
        }
        // A header filled in afterwards, as MCAP does for a chunk, in bytes
        // that have gone to the disk already.
        out.seek(SeekFrom::Start(10)).unwrap();
        out.write_all(b"header").unwrap();
        expected[10..16].copy_from_slice(b"header");
        assert_eq!(out.stream_position().unwrap(), 16);
        out.seek(SeekFrom::End(0)).unwrap();
        out.write_all(b"tail").unwrap();
        expected.extend_from_slice(b"tail");
        if cfg!(target_os = "linux") {
            assert!(out.is_streaming(), "a regular file takes the requests");
            assert!(
                out.cached_bytes() <= (WINDOWS_IN_FLIGHT as u64 + 1) * (2 * 4096 + 3000),
                "{} bytes left in the cache",
                out.cached_bytes()
            );
        }
        out.into_file().unwrap();
        let mut back = Vec::new();
        File::open(&path).unwrap().read_to_end(&mut back).unwrap();
        assert_eq!(back, expected);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn windows_go_as_they_fill_until_the_writer_goes_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut out = StreamingFile::new(File::create(dir.path().join("w.bin")).unwrap(), 1000);
        // Front to back: every window goes once it is full.
        for _ in 0..5 {
            out.write_all(&[1u8; 1000]).unwrap();
            assert_eq!(out.submitted, out.end, "a full window waits for nothing");
        }
        // Once the writer has gone back, it waits for the return to the end
        // (or for two windows).
        out.seek(SeekFrom::Start(10)).unwrap();
        out.write_all(b"x").unwrap();
        out.seek(SeekFrom::End(0)).unwrap();
        out.write_all(&[2u8; 1000]).unwrap();
        assert_eq!(
            out.end - out.submitted,
            1000,
            "held until the writer returns"
        );
        out.write_all(&[3u8; 1000]).unwrap();
        assert_eq!(out.submitted, out.end, "two windows go anyway");
        out.seek(SeekFrom::Start(6000)).unwrap();
        out.write_all(b"y").unwrap();
        out.seek(SeekFrom::End(0)).unwrap();
        out.write_all(&[4u8; 1000]).unwrap();
        assert_eq!(out.end - out.submitted, 1000);
        out.seek(SeekFrom::Start(7500)).unwrap();
        out.seek(SeekFrom::End(0)).unwrap();
        assert_eq!(
            out.submitted, out.end,
            "the return to the end hands it over"
        );
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_file_that_cannot_stream_is_written_plainly() {
        // /dev/null takes writes but is no regular file: sync_file_range
        // refuses it, and the writer goes on without the page-cache work.
        let mut out =
            StreamingFile::new(File::options().write(true).open("/dev/null").unwrap(), 1024);
        for _ in 0..10 {
            out.write_all(&[7u8; 700]).unwrap();
        }
        out.flush().unwrap();
        assert!(!out.is_streaming());
        assert_eq!(out.stream_position().unwrap(), 7000);
    }
}
