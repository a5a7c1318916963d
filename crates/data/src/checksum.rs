//! FNV-1a 64 checksums ([`planguard_util::fnv1a64`]): an integrity check of files (a flipped
//! byte, a truncated copy), not a cryptographic hash.

pub use planguard_util::{fnv1a64, Fnv1a64};
