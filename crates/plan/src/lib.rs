//! planguard-plan: from the world and the data to a failure-aware plan.
//!
//! - [`collect`]: random robot executions (the paper's D_M), labelled per step by the supervisor.
//! - [`teleop`]: user demonstrations, by a scripted teleoperator (like a person with a remote).
//! - [`controllers`]: one Dynamic Movement Primitive controller per action, learned from D_N.
//! - [`learn`]: the learning pipeline, from D_M and a few demonstrations to a plan.
//! - [`bundle`]: the failure-aware plan as a folder a user keeps, inspects and ships.
//! - [`executor`]: runs a plan with a check after every action.

pub mod bundle;
pub mod collect;
pub mod controllers;
pub mod executor;
pub mod learn;
pub mod teleop;
