//! CDR (OMG XCDR1, little endian), the encoding ROS 2 messages have on the
//! wire and in rosbag2 files: a 4-byte encapsulation header `00 01 00 00`,
//! then every primitive aligned to its own size (at most 8) counted from the
//! end of the header; strings as `u32` length (NUL included), bytes, NUL;
//! sequences as `u32` count, then the elements; fixed arrays without a count.

/// A CDR message being written.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

/// The encapsulation header: CDR_LE.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl CdrWriter {
    /// An empty message (the encapsulation header only).
    pub fn new() -> Self {
        Self {
            buf: HEADER.to_vec(),
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER.len();
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    /// `uint8` / `bool`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    /// `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A fixed-size `float64[N]` (no count).
    pub fn f64_array(&mut self, v: &[f64]) -> &mut Self {
        v.iter().for_each(|x| {
            self.f64(*x);
        });
        self
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        self.f64_array(v)
    }

    /// A `uint8[]` sequence.
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.u32(v.len() as u32);
        self.buf.extend_from_slice(v);
        self
    }

    /// `string`.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// The encoded message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `std_msgs/Header{stamp: {1, 2}, frame_id: "ab"}` then a float64:
    /// the string ends at payload offset 15, the double is aligned to 16
    /// (offsets count from the end of the 4-byte encapsulation header).
    #[test]
    fn header_then_double_is_aligned() {
        let mut w = CdrWriter::new();
        w.i32(1).u32(2).string("ab").f64(1.0);
        let b = w.finish();
        assert_eq!(&b[..4], &HEADER);
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[8..12], &2u32.to_le_bytes());
        assert_eq!(&b[12..16], &3u32.to_le_bytes());
        assert_eq!(&b[16..19], b"ab\0");
        assert_eq!(b[19], 0);
        assert_eq!(&b[20..28], &1.0f64.to_le_bytes());
        assert_eq!(b.len(), 28);
    }
}
