//! The small infrastructure every planguard crate shares, written once:
//!
//! - [`write_atomic`]: a file appears whole or not at all (a temp file, `fsync`, a rename);
//! - [`Rng`] and [`SplitMix64`]: the seeded generators, written here rather than taken from a
//!   crate so that a random stream never changes with a dependency's version (same seed, same
//!   episode, bit for bit);
//! - [`wrap_angle`]: one convention for headings, (-pi, pi];
//! - [`fnv1a64`]: the integrity checksum of datasets, plan bundles and model files;
//! - [`cache`]: the keyed cache of every reusable stage (learning's stages, the reproduction's
//!   rows), reused only when the key it was made with is this run's.
//!
//! It depends on nothing of planguard, so every crate can use it; each maps [`UtilError`] into
//! its own error enum.

mod angle;
pub mod cache;
mod checksum;
mod error;
mod fs;
mod rng;

pub use angle::wrap_angle;
pub use checksum::{fnv1a64, Fnv1a64};
pub use error::{Result, UtilError};
pub use fs::{is_temp_name, remove_stale_temps, temp_path, write_atomic, StagedDir};
pub use rng::{derive_seed, splitmix64, Rng, SplitMix64};
