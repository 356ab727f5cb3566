//! Camera frames over a TCP stream, from `deckland sitl` to `deckland fly` on loopback.
//!
//! Each frame is a 32-byte little-endian header, then its pixels, row-major 8-bit gray:
//!
//! | bytes | field |
//! |---|---|
//! | 0–3 | magic `DKLF` |
//! | 4–7 | version, 1 |
//! | 8–15 | frame sequence number |
//! | 16–23 | capture time, µs on the autopilot's clock (the HIGHRES_IMU `time_usec` clock) |
//! | 24–27 | width |
//! | 28–31 | height |
//!
//! The flight side maps the capture time to its own clock with the autopilot link's offset.

use std::io::{Read, Write};
use std::sync::Arc;

use deckland_flight::vision::Image;

pub const MAGIC: &[u8; 4] = b"DKLF";
pub const VERSION: u32 = 1;
/// Largest frame accepted (4096 × 4096).
pub const MAX_PIXELS: usize = 4096 * 4096;

/// One frame as sent: sequence, capture time (µs, autopilot clock) and image.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamFrame {
    pub seq: u64,
    pub t_capture_us: u64,
    /// Shared with the camera frame it came from (no copy of the pixels).
    pub image: Arc<Image>,
}

pub fn write_frame(w: &mut impl Write, f: &StreamFrame) -> std::io::Result<()> {
    let mut h = [0u8; 32];
    h[0..4].copy_from_slice(MAGIC);
    h[4..8].copy_from_slice(&VERSION.to_le_bytes());
    h[8..16].copy_from_slice(&f.seq.to_le_bytes());
    h[16..24].copy_from_slice(&f.t_capture_us.to_le_bytes());
    h[24..28].copy_from_slice(&f.image.width.to_le_bytes());
    h[28..32].copy_from_slice(&f.image.height.to_le_bytes());
    w.write_all(&h)?;
    w.write_all(&f.image.data)
}

/// Reads one frame; `Ok(None)` at a clean end of stream. A bad header is an error (the stream
/// cannot be resynchronised).
pub fn read_frame(r: &mut impl Read) -> std::io::Result<Option<StreamFrame>> {
    let mut h = [0u8; 32];
    match r.read_exact(&mut h) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    if &h[0..4] != MAGIC {
        return Err(bad("frame stream: bad magic".into()));
    }
    let u32_at = |i: usize| u32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    let u64_at = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&h[i..i + 8]);
        u64::from_le_bytes(b)
    };
    if u32_at(4) != VERSION {
        return Err(bad(format!("frame stream: version {}", u32_at(4))));
    }
    let (width, height) = (u32_at(24), u32_at(28));
    let n = width as usize * height as usize;
    if n > MAX_PIXELS {
        return Err(bad(format!("frame stream: {width}×{height} too large")));
    }
    let mut data = vec![0u8; n];
    r.read_exact(&mut data)?;
    Ok(Some(StreamFrame {
        seq: u64_at(8),
        t_capture_us: u64_at(16),
        image: Arc::new(Image {
            width,
            height,
            data,
        }),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_bad_headers_are_errors() {
        let f = StreamFrame {
            seq: 7,
            t_capture_us: 1_234_567,
            image: Arc::new(Image::filled(4, 3, 9)),
        };
        let mut buf = Vec::new();
        write_frame(&mut buf, &f).unwrap();
        write_frame(&mut buf, &f).unwrap();
        let mut r = &buf[..];
        assert_eq!(read_frame(&mut r).unwrap().unwrap(), f);
        assert_eq!(read_frame(&mut r).unwrap().unwrap(), f);
        assert!(read_frame(&mut r).unwrap().is_none());
        let mut bad = buf.clone();
        bad[0] = b'X';
        assert!(read_frame(&mut &bad[..]).is_err());
        let mut huge = buf.clone();
        huge[24..28].copy_from_slice(&100_000u32.to_le_bytes());
        assert!(read_frame(&mut &huge[..]).is_err());
        assert!(read_frame(&mut &buf[..40]).is_err());
    }
}
