//! CDR, the byte layout of ROS 2 messages (OMG XCDR1 as Fast DDS and Cyclone DDS write it): a
//! 4-byte encapsulation header (`00 01 00 00` for little-endian), then the fields in order, each
//! primitive aligned to its own size counted from the end of the header; a string is a `u32`
//! length including its NUL, the bytes and the NUL; a sequence is a `u32` count and its
//! elements; a fixed array is its elements alone. Only what the message types planguard reads
//! and writes need is here (`f64`, `i32`, `u32`, strings and sequences).

/// The encapsulation header of little-endian plain CDR (`CDR_LE`).
pub(crate) const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Reads fields out of one CDR message; every read says what was wanted when the bytes end.
pub(crate) struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header: only little-endian plain CDR is read (what ROS 2 writes
    /// on every common platform); big-endian and XCDR2 are refused by name.
    pub(crate) fn new(bytes: &'a [u8]) -> Result<Self, String> {
        if bytes.len() < 4 {
            return Err(format!(
                "{} bytes, shorter than the 4-byte CDR encapsulation header",
                bytes.len()
            ));
        }
        match [bytes[0], bytes[1]] {
            [0x00, 0x01] => Ok(CdrReader {
                body: &bytes[4..],
                pos: 0,
            }),
            [0x00, 0x00] => Err("big-endian CDR (CDR_BE) is not supported".into()),
            [a, b] => Err(format!(
                "encapsulation {a:02x} {b:02x} is not little-endian plain CDR (00 01); XCDR2 is not supported"
            )),
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let pad = (n.min(8) - self.pos % n.min(8)) % n.min(8);
        let start = self.pos + pad;
        let end = start.checked_add(n).filter(|&e| e <= self.body.len());
        match end {
            Some(end) => {
                self.pos = end;
                Ok(&self.body[start..end])
            }
            None => Err(format!(
                "message ends at byte {} while reading {what}",
                self.body.len() + 4
            )),
        }
    }

    /// A `float64`.
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, String> {
        let b = self.take(8, what)?;
        Ok(f64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    /// A `uint32`.
    pub(crate) fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }

    /// An `int32`.
    pub(crate) fn i32(&mut self, what: &str) -> Result<i32, String> {
        Ok(self.u32(what)? as i32)
    }

    /// A sequence length, checked against the bytes left (each element takes at least
    /// `min_size` bytes), so a damaged count cannot ask for gigabytes.
    pub(crate) fn len(&mut self, min_size: usize, what: &str) -> Result<usize, String> {
        let n = self.u32(what)? as usize;
        let left = self.body.len() - self.pos;
        if n.saturating_mul(min_size.max(1)) > left {
            return Err(format!(
                "{what}: {n} elements announced but only {left} bytes are left"
            ));
        }
        Ok(n)
    }

    /// A `string` (UTF-8; its trailing NUL dropped).
    pub(crate) fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.len(1, what)?;
        let b = self.take_bytes(n, what)?;
        let text = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(text.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }

    fn take_bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self.pos + n;
        if end > self.body.len() {
            return Err(format!("message ends while reading {what}"));
        }
        let b = &self.body[self.pos..end];
        self.pos = end;
        Ok(b)
    }

    /// A `float64[]`.
    pub(crate) fn f64_seq(&mut self, what: &str) -> Result<Vec<f64>, String> {
        let n = self.len(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A `string[]`.
    pub(crate) fn string_seq(&mut self, what: &str) -> Result<Vec<String>, String> {
        let n = self.len(4, what)?;
        (0..n).map(|_| self.string(what)).collect()
    }
}

/// Writes one little-endian CDR message, header first.
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    /// A message with its encapsulation header written.
    pub(crate) fn new() -> Self {
        CdrWriter {
            buf: CDR_LE.to_vec(),
        }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    /// A `float64`.
    pub(crate) fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `uint32`.
    pub(crate) fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub(crate) fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }

    /// A `string`.
    pub(crate) fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A `float64[]`.
    pub(crate) fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }

    /// A `string[]`.
    pub(crate) fn string_seq<S: AsRef<str>>(&mut self, v: &[S]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s.as_ref());
        }
    }

    /// The message's bytes.
    pub(crate) fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_align_from_the_end_of_the_header() {
        let mut w = CdrWriter::new();
        w.string("ab");
        w.f64(1.5);
        w.string_seq(&["x"]);
        w.f64_seq(&[2.0, -3.0]);
        let bytes = w.finish();
        // "ab\0" is 4 + 3 bytes, padded to 8 before the f64.
        assert_eq!(&bytes[4..15], &[3, 0, 0, 0, b'a', b'b', 0, 0, 0, 0, 0]);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.string("s").unwrap(), "ab");
        assert_eq!(r.f64("f").unwrap(), 1.5);
        assert_eq!(r.string_seq("names").unwrap(), vec!["x".to_string()]);
        assert_eq!(r.f64_seq("v").unwrap(), vec![2.0, -3.0]);
        assert!(r.f64("past the end").unwrap_err().contains("past the end"));
    }

    #[test]
    fn other_encapsulations_and_damaged_counts_are_refused() {
        assert!(CdrReader::new(&[0, 0, 0, 0])
            .err()
            .unwrap()
            .contains("big-endian"));
        assert!(CdrReader::new(&[0, 7, 0, 0])
            .err()
            .unwrap()
            .contains("XCDR2"));
        assert!(CdrReader::new(&[0, 1]).err().unwrap().contains("header"));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f]).unwrap();
        assert!(r.f64_seq("position").unwrap_err().contains("announced"));
    }
}
