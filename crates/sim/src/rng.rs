//! The seeded random generators: [`Rng`] (xoshiro256** with a Box-Muller normal sampler, the
//! only randomness source of the simulator), [`splitmix64`] and [`derive_seed`]. They live in
//! `planguard-util`, written there once, so that a random stream never changes with a
//! dependency's version.

pub use planguard_util::{derive_seed, splitmix64, Rng};
