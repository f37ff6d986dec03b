//! The streaming decoder: bytes in any chunks in, each frame (or a counted error) out as its
//! delimiter arrives.

use super::{DecodeError, Frame, MAX_WIRE_LEN, decode_frame};

/// Counts of what a [`Decoder`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes fed in.
    pub bytes: u64,
    /// Frames rejected for being overlong.
    pub overlong: u64,
    /// Frames rejected for bad COBS.
    pub cobs: u64,
    /// Frames rejected for being too short.
    pub too_short: u64,
    /// Frames rejected for a CRC mismatch.
    pub bad_crc: u64,
    /// Frames rejected for an unknown type.
    pub unknown_type: u64,
    /// Frames rejected for a body length that does not fit the type.
    pub bad_length: u64,
    /// HelloAcks of another protocol version.
    pub other_version: u64,
    /// The protocol version the last of those named.
    pub peer_version: Option<u16>,
}

impl DecoderStats {
    /// All rejected frames.
    pub fn errors(&self) -> u64 {
        self.overlong
            + self.cobs
            + self.too_short
            + self.bad_crc
            + self.unknown_type
            + self.bad_length
            + self.other_version
    }

    fn count(&mut self, e: &DecodeError) {
        match e {
            DecodeError::Overlong { .. } => self.overlong += 1,
            DecodeError::Cobs { .. } => self.cobs += 1,
            DecodeError::TooShort { .. } => self.too_short += 1,
            DecodeError::BadCrc { .. } => self.bad_crc += 1,
            DecodeError::UnknownType { .. } => self.unknown_type += 1,
            DecodeError::BadLength { .. } => self.bad_length += 1,
            DecodeError::OtherVersion {
                protocol_version, ..
            } => {
                self.other_version += 1;
                self.peer_version = Some(*protocol_version);
            }
        }
    }
}

/// A streaming decoder: feed it bytes in any chunks (partial reads of a serial port) and it
/// yields each frame, or a counted error for each damaged one, as its delimiter arrives.
/// Fixed-size, no allocation.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_WIRE_LEN],
    len: usize,
    /// Bytes discarded since the buffer overflowed, until the next delimiter.
    discarding: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_WIRE_LEN],
            len: 0,
            discarding: 0,
            stats: DecoderStats {
                frames: 0,
                bytes: 0,
                overlong: 0,
                cobs: 0,
                too_short: 0,
                bad_crc: 0,
                unknown_type: 0,
                bad_length: 0,
                other_version: 0,
                peer_version: None,
            },
        }
    }

    /// What the decoder has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Forget any partial frame (e.g. after the port was re-opened). Counters are kept.
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = 0;
    }

    /// Feed one byte. Returns a frame or an error when `byte` completes one; empty frames (two
    /// delimiters in a row, as senders use to resynchronise) yield nothing.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        self.stats.bytes += 1;
        if byte != 0x00 {
            if self.discarding > 0 {
                self.discarding += 1;
            } else if self.len < self.buf.len() {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.discarding = self.len + 1;
                self.len = 0;
            }
            return None;
        }
        let result = if self.discarding > 0 {
            Some(Err(DecodeError::Overlong {
                limit: MAX_WIRE_LEN,
                discarded: self.discarding,
            }))
        } else if self.len == 0 {
            None
        } else {
            Some(decode_frame(&mut self.buf[..self.len]))
        };
        self.len = 0;
        self.discarding = 0;
        match &result {
            Some(Ok(_)) => self.stats.frames += 1,
            Some(Err(e)) => self.stats.count(e),
            None => {}
        }
        result
    }

    /// Feed a chunk of bytes; the iterator yields each frame or error the chunk completes.
    /// Bytes of the chunk not consumed when the iterator is dropped are not fed.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
    }
}

/// The iterator of [`Decoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut Decoder,
    bytes: &'b [u8],
    pos: usize,
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Frame, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        while self.pos < self.bytes.len() {
            let byte = self.bytes[self.pos];
            self.pos += 1;
            if let Some(result) = self.decoder.push(byte) {
                return Some(result);
            }
        }
        None
    }
}
