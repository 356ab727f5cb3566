//! MAVLink over a serial port (an autopilot's TELEM port or USB): a byte stream, decoded with
//! [`super::codec::StreamDecoder`] since reads split frames anywhere. Address:
//! `serial:PATH:BAUD`, e.g. `serial:/dev/ttyACM0:921600`.

use std::io::{Read, Write};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SerialAddress {
    pub path: String,
    pub baud: u32,
}

impl std::str::FromStr for SerialAddress {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let rest = s
            .strip_prefix("serial:")
            .ok_or_else(|| format!("{s:?}: expected serial:PATH:BAUD"))?;
        let (path, baud) = rest
            .rsplit_once(':')
            .ok_or_else(|| format!("{s:?}: expected serial:PATH:BAUD"))?;
        let baud = baud
            .parse::<u32>()
            .ok()
            .filter(|b| *b > 0)
            .ok_or_else(|| format!("{s:?}: baud rate {baud:?} is not a positive integer"))?;
        Ok(SerialAddress {
            path: path.to_string(),
            baud,
        })
    }
}

/// One serial port.
pub struct SerialLink {
    port: TTYPort,
    buf: Vec<u8>,
}

impl SerialLink {
    pub fn open(a: &SerialAddress) -> std::io::Result<Self> {
        let port = serialport::new(&a.path, a.baud)
            .timeout(Duration::from_millis(50))
            .open_native()
            .map_err(|e| std::io::Error::other(format!("{}: {e}", a.path)))?;
        Ok(Self::from_port(port))
    }

    /// A link over an already open port (a pseudo-terminal in tests).
    pub fn from_port(port: TTYPort) -> Self {
        SerialLink {
            port,
            buf: vec![0; 4096],
        }
    }

    /// Waits up to `timeout` for bytes; `None` when none came.
    pub fn recv(&mut self, timeout: Duration) -> std::io::Result<Option<&[u8]>> {
        self.port
            .set_timeout(timeout.max(Duration::from_millis(1)))
            .map_err(std::io::Error::other)?;
        match self.port.read(&mut self.buf) {
            Ok(0) => Ok(None),
            Ok(n) => Ok(Some(&self.buf[..n])),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    pub fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.port.write_all(bytes)
    }

    pub fn try_clone(&self) -> std::io::Result<Self> {
        let port = self
            .port
            .try_clone_native()
            .map_err(std::io::Error::other)?;
        Ok(Self::from_port(port))
    }
}
