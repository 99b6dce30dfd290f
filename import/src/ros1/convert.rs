//! ROS 1 payloads turned into ROS 2 CDR, driven by the connection's own
//! message definition.
//!
//! ROS 1 serialisation is little-endian and unaligned, with `uint32`
//! lengths before strings and variable arrays; CDR (XCDR1, as ROS 2 writes
//! it) aligns every primitive to its size, measured from after the 4-byte
//! encapsulation header, and ends each string with a NUL its length counts.
//! The types change as ROS 2 changed them: `std_msgs/Header` loses `seq`,
//! `time` and `duration` become `builtin_interfaces/Time` and `Duration`.

use super::definition::{Array, Base, Definitions, MessageType, Primitive};

/// CDR encapsulation header: little-endian plain CDR.
const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Deepest nesting of values followed while converting.
const MAX_VALUE_DEPTH: usize = 64;
/// Bytes of CDR allowed beyond twice the ROS 1 payload. Every ROS 1 value
/// takes at most twice its bytes in CDR (padding is shorter than what it
/// pads); only types with no fields take a byte from nothing.
const EXPANSION_SLACK: usize = 64 * 1024;

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// Turns one ROS 1 message type's payloads into ROS 2 CDR payloads.
///
/// ```
/// use selfsense_import::ros1::Ros1ToCdr;
///
/// let definition = "time stamp\nstring name\n";
/// let converter = Ros1ToCdr::new("my_msgs/Event", definition)?;
/// let mut ros1 = Vec::new();
/// ros1.extend_from_slice(&7u32.to_le_bytes()); // stamp.secs
/// ros1.extend_from_slice(&5u32.to_le_bytes()); // stamp.nsecs
/// ros1.extend_from_slice(&2u32.to_le_bytes()); // name's length
/// ros1.extend_from_slice(b"hi");
/// let cdr = converter.convert(&ros1)?;
/// assert_eq!(&cdr[..4], &[0, 1, 0, 0]);
/// assert_eq!(&cdr[12..], &[3, 0, 0, 0, b'h', b'i', 0]);
/// assert_eq!(converter.ros2_type_name(), "my_msgs/msg/Event");
/// # Ok::<(), String>(())
/// ```
#[derive(Debug, Clone)]
pub struct Ros1ToCdr {
    definitions: Definitions,
    ros2_type_name: String,
}

/// Where converting went wrong: the message, and the field path outermost last.
struct Fault {
    message: String,
    path: Vec<String>,
}

impl Fault {
    fn new(message: String) -> Self {
        Self {
            message,
            path: Vec::new(),
        }
    }

    fn within(mut self, field: &str) -> Self {
        self.path.push(field.to_owned());
        self
    }
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Fault> {
        if self.remaining() < n {
            return Err(Fault::new(format!(
                "payload truncated: {n} bytes needed at offset {}, {} left",
                self.pos,
                self.remaining()
            )));
        }
        let out = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn u32(&mut self) -> Result<u32, Fault> {
        let bytes = self.take(4)?;
        Ok(u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]))
    }

    fn i32(&mut self) -> Result<i32, Fault> {
        let bytes = self.take(4)?;
        Ok(i32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]))
    }

    /// A length for `len` elements of at least `min_size` bytes each, checked
    /// against what is left (elements of no ROS 1 size are bounded by `budget`).
    fn length(&mut self, min_size: usize, budget: usize) -> Result<usize, Fault> {
        let at = self.pos;
        let len = self.u32()? as usize;
        let fits = if min_size == 0 {
            len <= budget
        } else {
            len.checked_mul(min_size)
                .is_some_and(|bytes| bytes <= self.remaining())
        };
        if fits {
            Ok(len)
        } else {
            Err(Fault::new(format!(
                "length {len} at offset {at} is more than the {} bytes left could hold",
                self.remaining()
            )))
        }
    }
}

struct Writer {
    buf: Vec<u8>,
    limit: usize,
}

impl Writer {
    fn align(&mut self, n: usize) {
        let offset = self.buf.len() - CDR_LE_HEADER.len();
        let pad = (n - offset % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    fn put(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.put(&v.to_le_bytes());
    }

    fn budget(&self) -> usize {
        self.limit.saturating_sub(self.buf.len())
    }
}

impl Ros1ToCdr {
    /// A converter for ROS 1 type `ros1_type` (`pkg/Type`; `pkg/msg/Type` is
    /// accepted too) from its connection's `message_definition`.
    pub fn new(ros1_type: &str, definition: &str) -> Result<Self, String> {
        let root = super::definition::normalise_type_name(ros1_type)?;
        let definitions = Definitions::parse(&root, definition)
            .map_err(|e| format!("cannot read the message definition of `{root}`: {e}"))?;
        let (package, name) = root
            .split_once('/')
            .expect("a normalised type name is package/Type");
        Ok(Self {
            definitions,
            ros2_type_name: format!("{package}/msg/{name}"),
        })
    }

    /// The ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    #[must_use]
    pub fn ros2_type_name(&self) -> &str {
        &self.ros2_type_name
    }

    /// The ROS 2 `ros2msg` schema in rosbag2's concatenated form: the type's
    /// fields and constants, then each type it uses after a line of 80 `=`
    /// and `MSG: pkg/Type` (comments are not carried over).
    #[must_use]
    pub fn ros2_schema(&self) -> String {
        self.definitions.ros2_schema()
    }

    /// The CDR payload (encapsulation header included) of one ROS 1 payload.
    /// A payload shorter or longer than its definition says is an error.
    pub fn convert(&self, ros1: &[u8]) -> Result<Vec<u8>, String> {
        let limit = ros1.len().saturating_mul(2).saturating_add(EXPANSION_SLACK);
        let mut buf = Vec::with_capacity(ros1.len() + ros1.len() / 8 + 64);
        buf.extend_from_slice(&CDR_LE_HEADER);
        let mut w = Writer { buf, limit };
        let mut r = Reader { data: ros1, pos: 0 };
        self.message(0, &mut r, &mut w, 0).map_err(|fault| {
            let mut path = fault.path;
            path.reverse();
            if path.is_empty() {
                format!("{}: {}", self.ros2_type_name, fault.message)
            } else {
                format!(
                    "{} field `{}`: {}",
                    self.ros2_type_name,
                    path.join("."),
                    fault.message
                )
            }
        })?;
        if r.remaining() != 0 {
            return Err(format!(
                "{}: {} bytes left over after the message (payload longer than its definition)",
                self.ros2_type_name,
                r.remaining()
            ));
        }
        Ok(w.buf)
    }

    fn message(
        &self,
        ty: usize,
        r: &mut Reader<'_>,
        w: &mut Writer,
        depth: usize,
    ) -> Result<(), Fault> {
        if depth >= MAX_VALUE_DEPTH {
            return Err(Fault::new(format!(
                "values nest deeper than {MAX_VALUE_DEPTH} levels"
            )));
        }
        let message_type: &MessageType = &self.definitions.types[ty];
        if message_type.empty_in_ros2 {
            // ROS 2 gives a type with no fields one placeholder byte.
            if w.budget() == 0 {
                return Err(Fault::new(
                    "the message expands past twice its size (too many empty values)".into(),
                ));
            }
            w.put(&[0]);
        }
        for field in &message_type.fields {
            self.field(field.base, field.array, field.dropped, r, w, depth)
                .map_err(|f| f.within(&field.name))?;
        }
        Ok(())
    }

    fn field(
        &self,
        base: Base,
        array: Array,
        dropped: bool,
        r: &mut Reader<'_>,
        w: &mut Writer,
        depth: usize,
    ) -> Result<(), Fault> {
        let count = match array {
            Array::Single => 1,
            Array::Fixed(n) => n,
            Array::Variable => {
                let len = r.length(self.min_size(base), w.budget())?;
                w.u32(len as u32);
                len
            }
        };
        match base {
            Base::Primitive(p) => {
                primitives(p, count, dropped, r, w)?;
            }
            // ROS 1 time and ROS 2 Time hold the same 8 bytes (a time before
            // 2038 has the same `sec` as `int32` and `uint32`).
            Base::Time => {
                let bytes = r.take(count.checked_mul(8).ok_or_else(too_long)?)?;
                if count > 0 {
                    w.align(4);
                    w.put(bytes);
                }
            }
            Base::Duration => {
                for _ in 0..count {
                    duration(r, w)?;
                }
            }
            Base::String => {
                for _ in 0..count {
                    string(r, w)?;
                }
            }
            Base::Message(ty) => {
                for _ in 0..count {
                    self.message(ty, r, w, depth + 1)?;
                }
            }
        }
        Ok(())
    }

    fn min_size(&self, base: Base) -> usize {
        match base {
            Base::Primitive(p) => p.size(),
            Base::String => 4,
            Base::Time | Base::Duration => 8,
            Base::Message(ty) => self.definitions.types[ty].min_ros1_size,
        }
    }
}

fn too_long() -> Fault {
    Fault::new("array too long".into())
}

/// `count` primitives, copied in one piece: both sides are little-endian
/// and CDR pads only before the first element.
fn primitives(
    p: Primitive,
    count: usize,
    dropped: bool,
    r: &mut Reader<'_>,
    w: &mut Writer,
) -> Result<(), Fault> {
    let size = p.size();
    let bytes = r.take(count.checked_mul(size).ok_or_else(too_long)?)?;
    if !dropped && count > 0 {
        w.align(size);
        w.put(bytes);
    }
    Ok(())
}

/// ROS 1 `duration` (`int32 secs`, `int32 nsecs`) as ROS 2 `Duration`
/// (`int32 sec`, `uint32 nanosec` within the second).
fn duration(r: &mut Reader<'_>, w: &mut Writer) -> Result<(), Fault> {
    let secs = i64::from(r.i32()?);
    let nsecs = i64::from(r.i32()?);
    let total = secs * NANOS_PER_SEC + nsecs;
    let sec = i32::try_from(total.div_euclid(NANOS_PER_SEC))
        .map_err(|_| Fault::new(format!("duration {secs} s {nsecs} ns is out of range")))?;
    let nanosec = total.rem_euclid(NANOS_PER_SEC) as u32;
    w.align(4);
    w.put(&sec.to_le_bytes());
    w.put(&nanosec.to_le_bytes());
    Ok(())
}

/// ROS 1 string (`uint32` length, bytes) as CDR (length with the NUL, bytes, NUL).
fn string(r: &mut Reader<'_>, w: &mut Writer) -> Result<(), Fault> {
    let len = r.length(1, 0)?;
    let bytes = r.take(len)?;
    let with_nul = u32::try_from(len + 1).map_err(|_| too_long())?;
    w.u32(with_nul);
    w.put(bytes);
    w.put(&[0]);
    Ok(())
}

#[cfg(test)]
mod tests;
