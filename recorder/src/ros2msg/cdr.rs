//! Little-endian CDR (XCDR1, the encoding ROS 2's DDS middlewares use), with
//! the 4-byte encapsulation header and alignment measured from after it.

use super::CdrError;

/// Encapsulation header for little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header for big-endian plain CDR (decoded, never written).
const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Longest sequence we accept when decoding, so a corrupt length cannot make
/// us allocate gigabytes: a 4K `bgra8` image is ~33 MB, well under this.
const MAX_SEQUENCE_BYTES: usize = 256 * 1024 * 1024;

/// Serialises values into a CDR payload, header included.
#[derive(Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::with_capacity(64)
    }
}

impl CdrWriter {
    /// A writer whose buffer starts with room for `capacity` payload bytes.
    #[must_use]
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + 4);
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf }
    }

    /// A writer that fills `buf` (emptied first), keeping its allocation:
    /// serialising into one reused buffer spares a large image a fresh
    /// allocation, and its growth, every message.
    #[must_use]
    pub fn reuse(mut buf: Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf }
    }

    /// The finished payload.
    #[must_use]
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let offset = self.buf.len() - 4;
        let pad = (n - offset % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes a `bool` as one byte.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `uint64`.
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an `int64`.
    pub fn i64(&mut self, v: i64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `uint32[]`.
    pub fn u32_seq(&mut self, v: &[u32]) {
        self.length(v.len());
        for x in v {
            self.u32(*x);
        }
    }

    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    fn length(&mut self, len: usize) {
        // Lengths above u32::MAX cannot be expressed in CDR; such a message is
        // far beyond anything a camera or a joint-state publisher produces.
        self.u32(u32::try_from(len).unwrap_or(u32::MAX));
    }

    /// Writes a `string`: length including the terminating NUL, bytes, NUL.
    pub fn string(&mut self, v: &str) {
        self.length(v.len() + 1);
        self.buf.extend_from_slice(v.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `uint8[]`.
    pub fn bytes(&mut self, v: &[u8]) {
        self.length(v.len());
        self.buf.extend_from_slice(v);
    }

    /// Writes a `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.length(v.len());
        self.f64_array(v);
    }

    /// Writes a fixed-size `float64[N]` (no length prefix).
    pub fn f64_array(&mut self, v: &[f64]) {
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// Writes a `string[]`.
    pub fn string_seq(&mut self, v: &[String]) {
        self.length(v.len());
        for s in v {
            self.string(s);
        }
    }
}

/// Reads values back from a CDR payload, header included.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and positions the reader after it.
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        let Some((header, body)) = payload.split_first_chunk::<4>() else {
            return Err(CdrError::Truncated { needed: 4, at: 0 });
        };
        let little_endian = match *header {
            CDR_LE_HEADER => true,
            CDR_BE_HEADER => false,
            other => return Err(CdrError::Encapsulation(other)),
        };
        Ok(Self {
            body,
            pos: 0,
            little_endian,
        })
    }

    /// Bytes left after the current position.
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        self.take(pad).map(|_| ())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        if self.remaining() < n {
            return Err(CdrError::Truncated {
                needed: n,
                at: self.pos + 4,
            });
        }
        let out = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let bytes = self.take(N)?;
        let mut out = [0; N];
        out.copy_from_slice(bytes);
        if !self.little_endian {
            out.reverse();
        }
        Ok(out)
    }

    /// Reads a `uint8`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }

    /// Reads a `bool`.
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }

    /// Reads a `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.fixed()?))
    }

    /// Reads an `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.fixed()?))
    }

    /// Reads a `uint64`.
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        Ok(u64::from_le_bytes(self.fixed()?))
    }

    /// Reads an `int64`.
    pub fn i64(&mut self) -> Result<i64, CdrError> {
        Ok(i64::from_le_bytes(self.fixed()?))
    }

    /// Reads a `uint32[]`.
    pub fn u32_seq(&mut self) -> Result<Vec<u32>, CdrError> {
        let len = self.length(4)?;
        (0..len).map(|_| self.u32()).collect()
    }

    /// Reads a `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.fixed()?))
    }

    fn length(&mut self, element_size: usize) -> Result<usize, CdrError> {
        let len = self.u32()? as usize;
        if len.saturating_mul(element_size.max(1)) > MAX_SEQUENCE_BYTES
            || len.saturating_mul(element_size) > self.remaining() + 8
        {
            return Err(CdrError::LengthOverflow {
                len,
                at: self.pos + 4,
            });
        }
        Ok(len)
    }

    /// Reads a `string`.
    pub fn string(&mut self) -> Result<String, CdrError> {
        let len = self.length(1)?;
        if len == 0 {
            // Some middlewares write an empty string as length 0 with no NUL.
            return Ok(String::new());
        }
        let bytes = self.take(len)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::InvalidUtf8 { at: self.pos + 4 })
    }

    /// Reads a `uint8[]`.
    pub fn bytes(&mut self) -> Result<Vec<u8>, CdrError> {
        let len = self.length(1)?;
        Ok(self.take(len)?.to_vec())
    }

    /// Reads a `float64[]`.
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, CdrError> {
        let len = self.length(8)?;
        (0..len).map(|_| self.f64()).collect()
    }

    /// Reads a fixed-size `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64()?;
        }
        Ok(out)
    }

    /// Reads a `string[]`.
    pub fn string_seq(&mut self) -> Result<Vec<String>, CdrError> {
        let len = self.length(4)?;
        (0..len).map(|_| self.string()).collect()
    }
}
