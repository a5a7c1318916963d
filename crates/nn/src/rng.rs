//! The nets' seeded generator: SplitMix64, written once in `planguard-util` so that every
//! result is reproducible bit for bit and never changes with a dependency's version.
//!
//! The crate never uses thread or time based randomness; every random choice (weight
//! initialisation, task sampling, shuffling, validation split) goes through one of these.

/// The nets' generator ([`planguard_util::SplitMix64`]; the world's is `planguard_sim::Rng`).
pub use planguard_util::SplitMix64 as Rng;
