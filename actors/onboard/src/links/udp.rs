//! MAVLink over UDP, one datagram at a time.
//!
//! Addresses as MAVLink tools write them: `udpin:HOST:PORT` listens (and answers the last peer
//! heard from: a ground station or a simulator that sends first), `udpout:HOST:PORT` sends to a
//! fixed peer (and accepts replies from anyone), `udp:HOST:PORT` is `udpin`.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

/// Largest datagram read; MAVLink 2 frames are at most 280 bytes, several may share one.
pub const MAX_DATAGRAM: usize = 65_507;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UdpMode {
    Listen,
    Connect,
}

/// A parsed link address.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UdpAddress {
    pub mode: UdpMode,
    pub addr: SocketAddr,
}

impl std::str::FromStr for UdpAddress {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (mode, rest) = match s.split_once(':') {
            Some(("udpin" | "udp", r)) => (UdpMode::Listen, r),
            Some(("udpout", r)) => (UdpMode::Connect, r),
            _ => {
                return Err(format!(
                    "{s:?}: expected udpin:HOST:PORT, udpout:HOST:PORT or udp:HOST:PORT"
                ));
            }
        };
        let addr = rest
            .to_socket_addrs()
            .map_err(|e| format!("{s:?}: {e}"))?
            .next()
            .ok_or_else(|| format!("{s:?}: no address"))?;
        // Nothing can be sent to port 0 (listening on it takes any free port, which is fine).
        if mode == UdpMode::Connect && addr.port() == 0 {
            return Err(format!("{s:?}: udpout needs the peer's port, not 0"));
        }
        Ok(UdpAddress { mode, addr })
    }
}

/// One UDP endpoint.
pub struct UdpLink {
    socket: UdpSocket,
    mode: UdpMode,
    peer: Option<SocketAddr>,
    buf: Vec<u8>,
    /// The read timeout last set on the socket (set only when it changes).
    read_timeout: Option<Duration>,
    /// Sends dropped because no peer is known yet (`udpin` before the first datagram).
    pub sends_without_peer: u64,
}

impl UdpLink {
    pub fn open(address: &UdpAddress) -> std::io::Result<Self> {
        let (socket, peer) = match address.mode {
            UdpMode::Listen => (UdpSocket::bind(address.addr)?, None),
            UdpMode::Connect => {
                let any: SocketAddr = if address.addr.is_ipv4() {
                    "0.0.0.0:0".parse().expect("address")
                } else {
                    "[::]:0".parse().expect("address")
                };
                (UdpSocket::bind(any)?, Some(address.addr))
            }
        };
        Ok(UdpLink {
            socket,
            mode: address.mode,
            peer,
            buf: vec![0; MAX_DATAGRAM],
            read_timeout: None,
            sends_without_peer: 0,
        })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Waits up to `timeout` for one datagram (`None` on timeout). In `udpin` mode its sender
    /// becomes the peer.
    pub fn recv(&mut self, timeout: Duration) -> std::io::Result<Option<&[u8]>> {
        let timeout = timeout.max(Duration::from_micros(1));
        if self.read_timeout != Some(timeout) {
            self.socket.set_read_timeout(Some(timeout))?;
            self.read_timeout = Some(timeout);
        }
        let r = self.socket.recv_from(&mut self.buf);
        self.received(r)
    }

    /// One datagram if one is waiting, without blocking (the socket blocks again after, so
    /// sends are never refused).
    pub fn poll(&mut self) -> std::io::Result<Option<&[u8]>> {
        self.socket.set_nonblocking(true)?;
        let r = self.socket.recv_from(&mut self.buf);
        self.socket.set_nonblocking(false)?;
        self.received(r)
    }

    /// A read's outcome: the datagram (its sender the `udpin` peer), or `None` when none came.
    fn received(
        &mut self,
        r: std::io::Result<(usize, SocketAddr)>,
    ) -> std::io::Result<Option<&[u8]>> {
        match r {
            Ok((n, from)) => {
                if self.mode == UdpMode::Listen {
                    self.peer = Some(from);
                }
                Ok(Some(&self.buf[..n]))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// Sends one datagram to the peer; `false` (counted) when there is none yet.
    pub fn send(&mut self, bytes: &[u8]) -> std::io::Result<bool> {
        match self.peer {
            Some(p) => {
                self.socket.send_to(bytes, p)?;
                Ok(true)
            }
            None => {
                self.sends_without_peer += 1;
                Ok(false)
            }
        }
    }

    /// A second handle on the same socket (a sender thread beside a receiver thread).
    pub fn try_clone(&self) -> std::io::Result<Self> {
        Ok(UdpLink {
            socket: self.socket.try_clone()?,
            mode: self.mode,
            peer: self.peer,
            buf: vec![0; MAX_DATAGRAM],
            read_timeout: None,
            sends_without_peer: 0,
        })
    }

    /// Sets the peer (a sender handle learns it from the receiver).
    pub fn set_peer(&mut self, peer: SocketAddr) {
        self.peer = Some(peer);
    }
}
