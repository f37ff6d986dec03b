//! Why a frame could not be encoded, or received bytes did not make one.

use super::{FrameType, PROTOCOL_VERSION};

#[cfg(doc)]
use super::Decoder;

/// Why a frame could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The caller's buffer is shorter than the frame.
    #[error(
        "wire encode: buffer of {got} bytes is too small for a {frame_type:?} frame of {needed} bytes"
    )]
    BufferTooSmall {
        /// The frame's type.
        frame_type: FrameType,
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer has.
        got: usize,
    },
}

/// Why received bytes did not make a frame. Every variant is counted by the [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// More bytes than the largest frame arrived without a delimiter; they were discarded up to
    /// the next 0x00.
    #[error("wire decode: no delimiter within {limit} bytes ({discarded} bytes discarded)")]
    Overlong {
        /// The largest encoded frame.
        limit: usize,
        /// How many bytes were thrown away.
        discarded: usize,
    },
    /// The bytes between two delimiters are not valid COBS.
    #[error("wire decode: invalid COBS encoding in a {len}-byte frame")]
    Cobs {
        /// Encoded length.
        len: usize,
    },
    /// Too short to hold a type byte and a CRC.
    #[error("wire decode: frame of {len} bytes is too short (at least 3)")]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match the frame's contents.
    #[error(
        "wire decode: CRC mismatch (frame says {received:#06x}, contents give {computed:#06x})"
    )]
    BadCrc {
        /// The CRC in the frame.
        received: u16,
        /// The CRC of the contents.
        computed: u16,
    },
    /// The type byte names no frame type.
    #[error("wire decode: unknown frame type {type_byte:#04x}")]
    UnknownType {
        /// The type byte received.
        type_byte: u8,
    },
    /// A HelloAck of another protocol version (its body has another length, and its first
    /// bytes name another version): the peer speaks `protocol_version`.
    #[error(
        "wire decode: a HelloAck of protocol version {protocol_version} ({got}-byte body; version {PROTOCOL_VERSION} has {expected})"
    )]
    OtherVersion {
        /// The version the HelloAck names.
        protocol_version: u16,
        /// This version's body length.
        expected: usize,
        /// The body length received.
        got: usize,
    },
    /// The body length does not match the type.
    #[error("wire decode: {frame_type:?} frame has a {got}-byte body, expected {expected}")]
    BadLength {
        /// The type byte's type.
        frame_type: FrameType,
        /// The type's body length.
        expected: usize,
        /// The body length received.
        got: usize,
    },
}
