//! planguard-sim: the simulated world.
pub mod error;
pub mod math;
pub mod rng;
pub mod robot;
pub mod scenario;
pub mod task;
pub use error::{Result, SimError};
