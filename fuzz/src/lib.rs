//! Fuzz targets for selfsense's parsers and stores, one file a target in
//! `tests/`: the CDR decoders of every message type, the session reader,
//! overview and sample table, `recover`, the label-store journal, CSV and
//! NDJSON import, the checkpoint loader and the dataset manifest.
//!
//! Each target starts from real files made by the real writers (a session
//! from the session writer, a journal from the label store, a checkpoint
//! from the model) and applies the fuzzer's input to them as [`Mutation`]s,
//! so most inputs get past the magic bytes and framing into the code that
//! parses what the framing declares. The property is the same everywhere:
//! any input gives a value or an error, never a panic or an abort.
//!
//! Under `cargo test` each target replays its corpus and then runs random
//! inputs for `BOLERO_RANDOM_TEST_TIME_MS` (one second by default);
//! `scripts/fuzz` runs each for longer, with libFuzzer when `cargo-bolero`
//! is installed.
//!
//! ```
//! use selfsense_fuzz::Mutation;
//! let mut bytes = vec![0u8; 16];
//! Mutation::Xor { at: 3, bits: 0x80 }.apply(&mut bytes);
//! assert_eq!(bytes[3], 0x80);
//! ```

/// One change to a seed file. Offsets wrap around the file's length, so
/// every value names a byte of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, bolero::TypeGenerator)]
pub enum Mutation {
    /// Flip these bits of one byte.
    Xor {
        /// Byte offset (modulo the length).
        at: u32,
        /// Bits to flip.
        bits: u8,
    },
    /// Overwrite eight bytes with a little-endian value: a length field
    /// that lies.
    Length {
        /// Byte offset (modulo the length).
        at: u32,
        /// Which lie: see [`LENGTHS`].
        which: u8,
        /// The value used when `which` picks "any".
        any: u64,
    },
    /// Cut the file here.
    Truncate {
        /// New length (modulo the length).
        at: u32,
    },
    /// Overwrite a run of bytes with one value.
    Fill {
        /// Byte offset (modulo the length).
        at: u32,
        /// Bytes to overwrite (at most 255).
        len: u8,
        /// The value.
        value: u8,
    },
}

/// The lengths [`Mutation::Length`] writes: the largest values, powers of
/// two that allocation and arithmetic trip over, zero, and any value.
pub const LENGTHS: [u64; 6] = [u64::MAX, u64::MAX - 15, 1 << 62, 1 << 41, 1 << 20, 0];

impl Mutation {
    /// Applies the change to `bytes` (nothing for an empty file).
    pub fn apply(self, bytes: &mut Vec<u8>) {
        if bytes.is_empty() {
            return;
        }
        let at = |offset: u32| offset as usize % bytes.len();
        match self {
            Self::Xor { at: offset, bits } => {
                let i = at(offset);
                bytes[i] ^= bits;
            }
            Self::Length {
                at: offset,
                which,
                any,
            } => {
                let value = LENGTHS.get(usize::from(which)).copied().unwrap_or(any);
                let i = at(offset);
                let end = (i + 8).min(bytes.len());
                bytes[i..end].copy_from_slice(&value.to_le_bytes()[..end - i]);
            }
            Self::Truncate { at: offset } => {
                let i = at(offset);
                bytes.truncate(i);
            }
            Self::Fill {
                at: offset,
                len,
                value,
            } => {
                let i = at(offset);
                let end = (i + usize::from(len)).min(bytes.len());
                bytes[i..end].fill(value);
            }
        }
    }
}

/// `seed` with every mutation applied, in order.
#[must_use]
pub fn mutated(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut bytes = seed.to_vec();
    for m in mutations {
        m.apply(&mut bytes);
    }
    bytes
}
