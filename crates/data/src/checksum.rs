//! FNV-1a 64 checksums: an integrity check of files (a flipped byte, a truncated copy), not a
//! cryptographic hash.

/// FNV-1a 64 of `bytes` as 16 hex digits.
pub fn fnv1a64(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64_raw(0xcbf2_9ce4_8422_2325, bytes))
}

/// FNV-1a 64 of `bytes` continuing from `h` (start with the offset basis, as
/// [`fnv1a64`] does), so several pieces hash as their concatenation.
pub(crate) fn fnv1a64_raw(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_fnv1a64_vectors() {
        assert_eq!(fnv1a64(b""), "cbf29ce484222325");
        assert_eq!(fnv1a64(b"a"), "af63dc4c8601ec8c");
        assert_eq!(fnv1a64(b"foobar"), "85944171f73967e8");
    }
}
