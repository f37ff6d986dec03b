//! The device boundary: one trait for "send a frame, take what has arrived", over any byte link.
//! [`SerialLink`] is the product's link (the simulator's pseudo-terminal, /dev/ttyACM*,
//! /dev/ttyUSB*); the mocks in [`crate::mock`] are for timing and fault tests.

use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

use slimdog_protocol::wire::{Decoder, DecoderStats, EncodeError, Frame, MAX_WIRE_LEN, encode};

/// Why the link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The port could not be opened.
    #[error("serial link: cannot open {port} at {baud} baud: {source}")]
    Open {
        /// The port's path.
        port: String,
        /// The baud rate.
        baud: u32,
        /// Why.
        #[source]
        source: serialport::Error,
    },
    /// The peer is gone (the pseudo-terminal was closed, the USB device unplugged).
    #[error("serial link: {port} is gone ({source})")]
    Lost {
        /// The port's path.
        port: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Another I/O failure.
    #[error("serial link: I/O on {port} failed: {source}")]
    Io {
        /// The port's path.
        port: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A frame could not be encoded (a bug: every frame fits `MAX_WIRE_LEN`).
    #[error("serial link: {0}")]
    Encode(#[from] EncodeError),
}

/// What is known of the process on the other end of the link (the simulator, whose link file
/// gives its pid). A lockstep wait uses it to tell a slow peer from a gone one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// Nothing is known (a real device, a port given by path).
    Unknown,
    /// The process exists; its scheduler state letter from `/proc/<pid>/stat` (`R` running or
    /// runnable, `S` sleeping, `D` waiting for the disk, `T` stopped by a signal, ...).
    Alive {
        /// Its pid.
        pid: u32,
        /// Its state letter.
        state: char,
    },
    /// The process has exited (or is a zombie).
    Gone {
        /// Its pid.
        pid: u32,
    },
}

impl Peer {
    /// The state of process `pid`, from `/proc/<pid>/stat`.
    pub fn of_process(pid: u32) -> Self {
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            return Peer::Gone { pid };
        };
        // "pid (comm) S ...": the state follows the last ')' (comm may hold any bytes).
        let state = stat
            .rfind(')')
            .and_then(|i| stat[i + 1..].trim_start().chars().next())
            .unwrap_or('?');
        match state {
            'Z' | 'X' | 'x' => Peer::Gone { pid },
            state => Peer::Alive { pid, state },
        }
    }

    /// What a state letter means, for the operator.
    pub fn state_name(state: char) -> &'static str {
        match state {
            'R' => "running or waiting for a CPU",
            'S' => "sleeping",
            'D' => "waiting for the disk",
            'T' => "stopped by a signal",
            't' => "stopped by a debugger",
            _ => "in an unusual state",
        }
    }
}

/// A byte stream to the device.
pub trait ByteLink {
    /// Write all of `bytes`.
    fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Read what has arrived into `buf`; when nothing has, wait up to `wait` for something.
    /// `Ok(0)`: nothing arrived.
    fn read_bytes(&mut self, buf: &mut [u8], wait: Duration) -> Result<usize, LinkError>;
    /// The process on the other end, where it is known.
    fn peer(&mut self) -> Peer {
        Peer::Unknown
    }
}

/// The device as the control loop sees it.
pub trait Device {
    /// Send one frame.
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError>;
    /// Hand every frame that has arrived to `sink`; when nothing has arrived, wait up to `wait`
    /// for something. Bad frames are counted by the decoder and dropped.
    fn poll(&mut self, wait: Duration, sink: &mut dyn FnMut(Frame)) -> Result<(), LinkError>;
    /// The decoder's counts (bad frames by kind).
    fn decoder_stats(&self) -> DecoderStats;
    /// The process on the other end, where it is known (the simulator).
    fn peer(&mut self) -> Peer {
        Peer::Unknown
    }
}

/// Frames over a [`ByteLink`]: COBS framing, CRC, a fixed receive buffer; no allocation.
#[derive(Debug)]
pub struct FramedDevice<L> {
    link: L,
    decoder: Decoder,
    rx: [u8; 256],
}

impl<L: ByteLink> FramedDevice<L> {
    /// Frames over `link`.
    pub fn new(link: L) -> Self {
        Self {
            link,
            decoder: Decoder::new(),
            rx: [0; 256],
        }
    }

    /// The underlying link.
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The underlying link, mutably.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }
}

impl<L: ByteLink> Device for FramedDevice<L> {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode(frame, &mut buf)?;
        self.link.write_bytes(&buf[..n])
    }

    fn poll(&mut self, wait: Duration, sink: &mut dyn FnMut(Frame)) -> Result<(), LinkError> {
        let mut wait = wait;
        loop {
            let n = self.link.read_bytes(&mut self.rx, wait)?;
            if n == 0 {
                return Ok(());
            }
            for frame in self.decoder.feed(&self.rx[..n]).flatten() {
                sink(frame);
            }
            // Drain what else is there without waiting.
            wait = Duration::ZERO;
        }
    }

    fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    fn peer(&mut self) -> Peer {
        self.link.peer()
    }
}

/// The serial port (serialport crate), 8N1.
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
    name: String,
    write_timeout: Duration,
    timeout: Duration,
    peer_pid: Option<u32>,
}

impl std::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLink")
            .field("name", &self.name)
            .field("peer_pid", &self.peer_pid)
            .finish()
    }
}

impl SerialLink {
    /// Open `path` at `baud`, 8N1, no flow control; a write blocked longer than `write_timeout`
    /// fails.
    pub fn open(path: &str, baud: u32, write_timeout: Duration) -> Result<Self, LinkError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(write_timeout)
            .open()
            .map_err(|source| LinkError::Open {
                port: path.to_string(),
                baud,
                source,
            })?;
        Ok(Self {
            port,
            name: path.to_string(),
            write_timeout,
            timeout: write_timeout,
            peer_pid: None,
        })
    }

    /// Drop whatever has arrived and not been read (a bootloader's bytes after a reset).
    pub fn discard_input(&mut self) -> Result<(), LinkError> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(|e| self.error(std::io::Error::other(e)))
    }

    /// The process that serves the port (the simulator's pid from its link file).
    pub fn with_peer_pid(mut self, pid: Option<u32>) -> Self {
        self.peer_pid = pid;
        self
    }

    fn error(&self, source: std::io::Error) -> LinkError {
        // On a pseudo-terminal a read after the peer closed gives BrokenPipe (even with bytes
        // still buffered) or EIO: the link is gone.
        let lost = matches!(
            source.kind(),
            ErrorKind::BrokenPipe | ErrorKind::UnexpectedEof | ErrorKind::NotConnected
        ) || source.raw_os_error() == Some(libc::EIO);
        if lost {
            LinkError::Lost {
                port: self.name.clone(),
                source,
            }
        } else {
            LinkError::Io {
                port: self.name.clone(),
                source,
            }
        }
    }
}

impl ByteLink for SerialLink {
    fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        // One timeout serves reads and writes in the serialport crate: writes get theirs.
        if self.timeout != self.write_timeout && self.port.set_timeout(self.write_timeout).is_ok() {
            self.timeout = self.write_timeout;
        }
        self.port.write_all(bytes).map_err(|e| self.error(e))
    }

    fn read_bytes(&mut self, buf: &mut [u8], wait: Duration) -> Result<usize, LinkError> {
        if wait.is_zero() {
            let available = self
                .port
                .bytes_to_read()
                .map_err(|e| self.error(std::io::Error::other(e)))?;
            if available == 0 {
                return Ok(0);
            }
        } else if self.timeout != wait && self.port.set_timeout(wait).is_ok() {
            self.timeout = wait;
        }
        match self.port.read(buf) {
            Ok(0) => Err(self.error(std::io::Error::from(ErrorKind::UnexpectedEof))),
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(self.error(e)),
        }
    }

    fn peer(&mut self) -> Peer {
        self.peer_pid.map_or(Peer::Unknown, Peer::of_process)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_alive_and_a_pid_that_does_not_exist_is_gone() {
        match Peer::of_process(std::process::id()) {
            Peer::Alive { state, .. } => assert!("RS".contains(state), "{state}"),
            other => panic!("{other:?}"),
        }
        // Above the kernel's pid_max (at most 2^22).
        assert_eq!(Peer::of_process(1 << 23), Peer::Gone { pid: 1 << 23 });
    }
}
