//! planguard-plan: from the world and the data to a failure-aware plan.
//!
//! - [`collect`]: random robot executions (the paper's D_M), labelled per step by the supervisor.
//! - [`teleop`]: user demonstrations, by a scripted teleoperator (like a person with a remote).
//! - [`controllers`]: one Dynamic Movement Primitive controller per action, learned from D_N.

pub mod collect;
pub mod controllers;
pub mod teleop;
