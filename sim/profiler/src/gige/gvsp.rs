//! GVSP, the GigE Vision stream protocol: one image (a profile buffer, or a container of
//! profiles) cut into UDP packets, and the packets of recent images again on request.
//!
//! Each packet: status u16, block id u16 (the image's number, 1..=65535, never 0), packet
//! format u8 (1 leader, 2 trailer, 3 payload), packet id u24, all big-endian. Packet 0 is
//! the leader (payload type 0x0001 image, timestamp, pixel format, width, height, offsets),
//! packets 1..=n carry the data, `packet size − 36` bytes each but the last (36: the IP, UDP
//! and GVSP headers, which the packet size counts), and packet n + 1 is the trailer.

use std::collections::VecDeque;
use std::sync::Arc;

/// PFNC Mono8: one byte per pixel (profile and partial-profile transmission).
pub const MONO8: u32 = 0x0108_0001;
/// PFNC Mono16: two bytes per pixel (container transmission).
pub const MONO16: u32 = 0x0110_0007;
/// IP (20) + UDP (8) + GVSP (8) header bytes, counted in the packet size.
pub const OVERHEAD: usize = 36;
/// Status of a packet the device no longer holds.
pub const PACKET_UNAVAILABLE: u16 = 0x800C;

const LEADER: u8 = 1;
const TRAILER: u8 = 2;
const PAYLOAD: u8 = 3;
const IMAGE: u16 = 0x0001;

/// One image to stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Device timestamp, ticks (ns here).
    pub timestamp: u64,
    /// PFNC pixel format ([`MONO8`] or [`MONO16`]).
    pub pixel_format: u32,
    /// Width, pixels.
    pub width: u32,
    /// Height, lines.
    pub height: u32,
    /// The image's bytes.
    pub data: Vec<u8>,
}

/// Cuts images into packets and keeps the recent ones for resends.
pub struct Packetizer {
    /// Data bytes per payload packet.
    chunk: usize,
    next_block: u16,
    retained: VecDeque<(u16, Arc<Image>)>,
    retained_bytes: usize,
    max_retained_bytes: usize,
    packet: Vec<u8>,
}

impl Packetizer {
    /// Packets of `packet_size` bytes (IP and UDP headers included, as GevSCPSPacketSize
    /// counts them); the images of the last `max_retained_bytes` kept for resends.
    pub fn new(packet_size: usize, max_retained_bytes: usize) -> Self {
        Self {
            chunk: packet_size.saturating_sub(OVERHEAD).max(4),
            next_block: 1,
            retained: VecDeque::new(),
            retained_bytes: 0,
            max_retained_bytes,
            packet: Vec::with_capacity(packet_size),
        }
    }

    /// Data packets of an image of `len` bytes.
    pub fn data_packets(&self, len: usize) -> u32 {
        u32::try_from(len.div_ceil(self.chunk)).unwrap_or(u32::MAX)
    }

    /// Streams `image` through `emit` (one call per packet, in order); returns its block id.
    pub fn send(&mut self, image: Image, mut emit: impl FnMut(&[u8])) -> u16 {
        let block = self.next_block;
        self.next_block = self.next_block.checked_add(1).unwrap_or(1);
        let image = Arc::new(image);
        let last = self.data_packets(image.data.len()) + 1;
        self.emit_range(block, &image, 0, last, &mut emit);
        self.retained_bytes += image.data.len();
        self.retained.push_back((block, image));
        while self.retained_bytes > self.max_retained_bytes && self.retained.len() > 1 {
            if let Some((_, old)) = self.retained.pop_front() {
                self.retained_bytes -= old.data.len();
            }
        }
        block
    }

    /// Packets `first..=last` of block `block` again; a block no longer held gets one
    /// `PACKET_UNAVAILABLE` packet. Returns the packets re-sent.
    pub fn resend(
        &mut self,
        block: u16,
        first: u32,
        last: u32,
        mut emit: impl FnMut(&[u8]),
    ) -> u32 {
        let Some(image) = self
            .retained
            .iter()
            .find(|(b, _)| *b == block)
            .map(|(_, i)| i.clone())
        else {
            self.packet.clear();
            header(&mut self.packet, PACKET_UNAVAILABLE, block, PAYLOAD, first);
            emit(&self.packet);
            return 0;
        };
        let end = (self.data_packets(image.data.len()) + 1).min(last);
        if first > end {
            return 0;
        }
        self.emit_range(block, &image, first, end, &mut emit);
        end - first + 1
    }

    fn emit_range(
        &mut self,
        block: u16,
        image: &Image,
        first: u32,
        last: u32,
        emit: &mut impl FnMut(&[u8]),
    ) {
        let n = self.data_packets(image.data.len());
        for id in first..=last {
            let p = &mut self.packet;
            p.clear();
            if id == 0 {
                header(p, 0, block, LEADER, 0);
                p.extend_from_slice(&0u16.to_be_bytes());
                p.extend_from_slice(&IMAGE.to_be_bytes());
                p.extend_from_slice(&image.timestamp.to_be_bytes());
                for v in [image.pixel_format, image.width, image.height, 0, 0] {
                    p.extend_from_slice(&v.to_be_bytes());
                }
                p.extend_from_slice(&[0; 4]);
            } else if id <= n {
                header(p, 0, block, PAYLOAD, id);
                let from = (id as usize - 1) * self.chunk;
                let to = (from + self.chunk).min(image.data.len());
                p.extend_from_slice(&image.data[from..to]);
            } else {
                header(p, 0, block, TRAILER, id);
                p.extend_from_slice(&0u16.to_be_bytes());
                p.extend_from_slice(&IMAGE.to_be_bytes());
                p.extend_from_slice(&image.height.to_be_bytes());
            }
            emit(p);
        }
    }
}

fn header(p: &mut Vec<u8>, status: u16, block: u16, format: u8, id: u32) {
    p.extend_from_slice(&status.to_be_bytes());
    p.extend_from_slice(&block.to_be_bytes());
    p.push(format);
    p.extend_from_slice(&id.to_be_bytes()[1..]);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(len: usize) -> Image {
        Image {
            timestamp: 0x0102_0304_0506_0708,
            pixel_format: MONO8,
            width: 8,
            height: (len / 8) as u32,
            data: (0..len).map(|i| i as u8).collect(),
        }
    }

    #[test]
    fn an_image_is_a_leader_full_payloads_and_a_trailer() {
        // 1060-byte packets carry 1024 data bytes (the SDK's setting).
        let mut p = Packetizer::new(1060, 1 << 20);
        let mut packets = Vec::new();
        let block = p.send(image(10_240 + 100), |b| packets.push(b.to_vec()));
        assert_eq!(block, 1);
        assert_eq!(packets.len(), 1 + 11 + 1);
        let leader = &packets[0];
        assert_eq!(&leader[..8], &[0, 0, 0, 1, LEADER, 0, 0, 0]);
        assert_eq!(leader.len(), 8 + 36);
        assert_eq!(&leader[10..12], &[0, 1]);
        assert_eq!(&leader[20..24], &MONO8.to_be_bytes());
        for (k, d) in packets[1..11].iter().enumerate() {
            assert_eq!(d.len(), 8 + 1024);
            assert_eq!(d[4], PAYLOAD);
            assert_eq!(&d[5..8], &[0, 0, k as u8 + 1]);
            assert_eq!(d[8], ((k * 1024) % 256) as u8);
        }
        assert_eq!(packets[11].len(), 8 + 100);
        let trailer = &packets[12];
        assert_eq!(&trailer[..8], &[0, 0, 0, 1, TRAILER, 0, 0, 12]);
        assert_eq!(&trailer[12..16], &((10_340 / 8) as u32).to_be_bytes());
    }

    #[test]
    fn resends_repeat_held_packets_and_refuse_gone_ones() {
        let mut p = Packetizer::new(1060, 30_000);
        let mut first = Vec::new();
        let b1 = p.send(image(10_240), |b| first.push(b.to_vec()));
        let mut again = Vec::new();
        assert_eq!(p.resend(b1, 3, 4, |b| again.push(b.to_vec())), 2);
        assert_eq!(again, first[3..=4]);
        // The trailer too, and no further than it.
        again.clear();
        assert_eq!(p.resend(b1, 11, 99, |b| again.push(b.to_vec())), 1);
        assert_eq!(again[0], first[11]);
        // Three more images push the first one out of the 30 000 bytes held.
        for _ in 0..3 {
            p.send(image(10_240), |_| {});
        }
        again.clear();
        assert_eq!(p.resend(b1, 3, 4, |b| again.push(b.to_vec())), 0);
        assert_eq!(again.len(), 1);
        assert_eq!(&again[0][..2], &PACKET_UNAVAILABLE.to_be_bytes());
    }

    #[test]
    fn block_ids_skip_zero() {
        let mut p = Packetizer::new(1060, 0);
        p.next_block = u16::MAX;
        assert_eq!(p.send(image(8), |_| {}), u16::MAX);
        assert_eq!(p.send(image(8), |_| {}), 1);
    }
}
