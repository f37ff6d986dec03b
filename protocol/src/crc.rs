//! The project's one CRC: CRC-16/IBM-3740 (also called CRC-16/CCITT-FALSE: poly 0x1021, init
//! 0xFFFF, no reflection, no xor-out; check value 0x29B1 for "123456789"), over every wire
//! frame ([`crate::wire`]) and the robot fingerprint's key groups ([`crate::identity`]).

use crc::{CRC_16_IBM_3740, Crc};

/// The CRC of every frame and every fingerprint group.
pub const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);
