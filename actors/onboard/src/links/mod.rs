//! MAVLink links: framing and signing ([`codec`]), transports ([`udp`], [`serial`]), the
//! camera frame stream of the simulator ([`frames`]), and the protocol components that the
//! link actors run: the autopilot ([`autopilot`]) and the ground station ([`gcs`]).

pub mod autopilot;
pub mod codec;
pub mod frames;
pub mod gcs;
pub mod serial;
pub mod udp;

use std::net::SocketAddr;
use std::time::Duration;

use arrayvec::ArrayVec;
use codec::{CodecStats, Decoder, Received, Signing, StreamDecoder, UnknownCommand};

/// Where a link goes: `udpin:`/`udpout:`/`udp:HOST:PORT`, or `serial:PATH:BAUD`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkAddress {
    Udp(udp::UdpAddress),
    Serial(serial::SerialAddress),
}

impl std::str::FromStr for LinkAddress {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.starts_with("serial:") {
            s.parse().map(LinkAddress::Serial)
        } else {
            s.parse().map(LinkAddress::Udp)
        }
    }
}

/// An open link, either transport.
pub enum Link {
    Udp(udp::UdpLink),
    Serial(serial::SerialLink),
}

impl Link {
    pub fn open(a: &LinkAddress) -> std::io::Result<Self> {
        Ok(match a {
            LinkAddress::Udp(u) => Link::Udp(udp::UdpLink::open(u)?),
            LinkAddress::Serial(s) => Link::Serial(serial::SerialLink::open(s)?),
        })
    }

    /// One datagram, or the bytes a serial read returned; `None` on timeout.
    pub fn recv(&mut self, timeout: Duration) -> std::io::Result<Option<&[u8]>> {
        match self {
            Link::Udp(l) => l.recv(timeout),
            Link::Serial(l) => l.recv(timeout),
        }
    }

    pub fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Link::Udp(l) => l.send(bytes).map(|_| ()),
            Link::Serial(l) => l.send(bytes),
        }
    }

    /// The UDP peer (a serial port has one fixed peer: `None`).
    pub fn peer(&self) -> Option<SocketAddr> {
        match self {
            Link::Udp(l) => l.peer(),
            Link::Serial(_) => None,
        }
    }

    pub fn set_peer(&mut self, p: SocketAddr) {
        if let Link::Udp(l) = self {
            l.set_peer(p)
        }
    }

    pub fn try_clone(&self) -> std::io::Result<Self> {
        Ok(match self {
            Link::Udp(l) => Link::Udp(l.try_clone()?),
            Link::Serial(l) => Link::Serial(l.try_clone()?),
        })
    }

    pub fn describe(&self) -> String {
        match self {
            Link::Udp(l) => l
                .local_addr()
                .map_or_else(|e| e.to_string(), |a| a.to_string()),
            Link::Serial(_) => "serial".into(),
        }
    }

    /// The decoder this transport needs: one datagram at a time, or a byte stream.
    pub fn decoder(&self, signing: Option<Signing>) -> AnyDecoder {
        match self {
            Link::Udp(_) => AnyDecoder::Datagram(Decoder::new(signing)),
            Link::Serial(_) => AnyDecoder::Stream(StreamDecoder::new(signing)),
        }
    }
}

pub enum AnyDecoder {
    Datagram(Decoder),
    Stream(StreamDecoder),
}

impl AnyDecoder {
    pub fn decode(&mut self, bytes: &[u8], out: &mut Vec<Received>) {
        match self {
            AnyDecoder::Datagram(d) => d.decode(bytes, out),
            AnyDecoder::Stream(d) => d.push(bytes, out),
        }
    }

    /// The COMMAND_LONGs of unknown command ids decoded since the last call.
    pub fn take_unknown_commands(&mut self) -> ArrayVec<UnknownCommand, 16> {
        match self {
            AnyDecoder::Datagram(d) => d.take_unknown_commands(),
            AnyDecoder::Stream(d) => d.decoder.take_unknown_commands(),
        }
    }

    pub fn stats(&self) -> &CodecStats {
        match self {
            AnyDecoder::Datagram(d) => &d.stats,
            AnyDecoder::Stream(d) => &d.decoder.stats,
        }
    }
}

/// Our HEARTBEAT: an onboard controller (no autopilot of its own), active.
pub fn onboard_heartbeat() -> mavlink::dialects::common::MavMessage {
    use mavlink::dialects::common::*;
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The COMMAND_ACK answering `command` from the sender of `to`.
pub fn command_ack(
    to: &Received,
    command: mavlink::dialects::common::MavCmd,
    result: mavlink::dialects::common::MavResult,
) -> mavlink::dialects::common::MavMessage {
    use mavlink::dialects::common::*;
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.header.system_id as u8,
        target_component: to.header.component_id,
    })
}
