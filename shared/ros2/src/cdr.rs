//! A CDR writer: XCDR1 plain CDR, little-endian, as ROS 2 (rmw over DDS, rosbag2, rmw_zenoh)
//! puts its messages on the wire.
//!
//! The 4-byte encapsulation header `00 01 00 00` (CDR_LE, no options) comes first. Each
//! primitive is then aligned to its own size (8 at most), counted from the byte after that
//! header. A string is its length with the terminating NUL as a `u32`, its bytes and the NUL;
//! a sequence is its element count as a `u32` and its elements; a fixed array is its elements.

/// Builds one CDR payload.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty payload: the encapsulation header only.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// An empty payload with room for `bytes` more.
    pub fn with_capacity(bytes: usize) -> Self {
        let mut buf = Vec::with_capacity(bytes + HEADER.len());
        buf.extend_from_slice(&HEADER);
        Self { buf }
    }

    /// The payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, to: usize) {
        let at = self.buf.len() - HEADER.len();
        let pad = (to - at % to) % to;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// A `bool` (one byte, 0 or 1).
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.buf.push(u8::from(v));
        self
    }

    /// A `uint8`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `float32`.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `string`. A NUL inside `s` would end the string early for every reader, so NULs
    /// are written as spaces.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.len(s.len() + 1);
        self.buf
            .extend(s.bytes().map(|b| if b == 0 { b' ' } else { b }));
        self.buf.push(0);
        self
    }

    /// A sequence's element count, before its elements.
    pub fn len(&mut self, n: usize) -> &mut Self {
        // A ROS message cannot hold 4 G elements; the conversions never build one.
        self.u32(u32::try_from(n).unwrap_or(u32::MAX))
    }

    /// Bytes as they are, after a [`len`](Self::len) (a `uint8[]` built in parts).
    pub fn raw(&mut self, b: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(b);
        self
    }

    /// A `uint8[]`: its length and its bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.len(b.len());
        self.buf.extend_from_slice(b);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_aligned_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7).u32(1).bool(true).f64(2.0).string("ab");
        let b = w.finish();
        assert_eq!(&b[..4], &HEADER);
        let body = &b[4..];
        assert_eq!(body[0], 7);
        assert_eq!(&body[1..4], &[0, 0, 0], "u32 padded to 4");
        assert_eq!(&body[4..8], &1u32.to_le_bytes());
        assert_eq!(body[8], 1);
        assert_eq!(&body[9..16], &[0; 7], "f64 padded to 8");
        assert_eq!(&body[16..24], &2.0f64.to_le_bytes());
        assert_eq!(&body[24..28], &3u32.to_le_bytes(), "length counts the NUL");
        assert_eq!(&body[28..31], b"ab\0");
    }

    #[test]
    fn a_nul_inside_a_string_does_not_cut_it() {
        let mut w = CdrWriter::new();
        w.string("a\0b");
        assert_eq!(&w.finish()[4..], &[4, 0, 0, 0, b'a', b' ', b'b', 0]);
    }
}
