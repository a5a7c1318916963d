//! Dynamic Movement Primitives (DMPs) for n degrees of freedom, with no ML dependencies.
//!
//! A DMP encodes a demonstrated motion as a spring-damper pulled to a goal plus a learned forcing
//! term driven by a decaying phase. Once fitted from one or a few demos it reproduces the motion
//! and generalises it to a new start, a new goal and a new duration, step by step for closed loop
//! or as a whole trajectory. This crate implements:
//!
//! - the paper's formulation (Park et al. 2008 / Hoffmann et al. 2009),
//!   `tau^2 y'' = alpha_y (beta_y (g - y) - tau y') + K f(x) - K x (g - y0)`, `K = alpha_y beta_y`,
//!   and the classic Ijspeert/Schaal form (forcing scaled by `g - y0`), see [`Formulation`];
//! - the canonical system `tau x' = -alpha_x x` and Gaussian basis functions
//!   `f(x) = sum psi_i(x) w_i x / sum psi_i(x)`, weights by joint least squares (or locally weighted
//!   regression per basis function, [`Regression`]), pooled over several demos of different lengths and sampling ([`Dmp::fit`]);
//! - rollout with new start, goal, duration and any `dt` ([`Dmp::rollout`]) and a step-wise
//!   [`DmpRunner`] that can be re-targeted and fed the measured state;
//! - angles (yaw) without wrap-around jumps ([`DmpConfig::angular_dofs`]);
//! - a [`CouplingTerm`] hook (with [`ObstacleAvoidance`] built in);
//! - a [`UnicycleTracker`] that turns a base-pose DMP's reference into differential-drive
//!   commands;
//! - CSV trajectories ([`Trajectory`]), versioned JSON model files, SVG plots ([`plot_svg`]).
//!
//! ```
//! use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory};
//! let demo = Trajectory::parse_csv("t,x,y\n0,0,0\n0.5,0.3,0.4\n1,1,0.5\n1.5,1.2,0.5\n", "demo.csv".as_ref())?;
//! let dmp = Dmp::fit(&DmpConfig::default(), &[demo])?;
//! let out = dmp.rollout(&RolloutSpec::new().with_start(vec![1.0, 1.0]).with_goal(vec![2.0, 0.0]))?;
//! assert_eq!(out.samples()[0], vec![1.0, 1.0]);
//! # Ok::<(), planguard_dmp::DmpError>(())
//! ```

mod config;
mod dmp;
mod error;
mod plot;
mod regression;
mod runner;
mod trajectory;
mod unicycle;

pub use config::{
    Basis, DmpConfig, Formulation, Regression, ARM_TORSO_DOFS, BASE_POSE_DOFS, DEFAULT_ALPHA_X,
};
pub use dmp::{Dmp, MAX_ROLLOUT_SAMPLES, MODEL_FORMAT, MODEL_VERSION};
pub use error::{DmpError, Result};
pub use plot::{plot_svg, write_plot_svg, PlotSeries};
pub use runner::{
    CouplingContext, CouplingTerm, DmpRunner, DmpState, ObstacleAvoidance, RolloutSpec,
    SUBSTEPS_PER_TAU,
};
pub use trajectory::{
    finite_differences, nearest_equivalent_angle, smoothed_derivatives, unwrap_angles, wrap_angle,
    Trajectory,
};
pub use unicycle::{
    pose_from_frame, pose_to_frame, to_goal_frame, velocity_from_frame, UnicycleCommand,
    UnicycleTracker,
};

/// Compiles the README's example, so it cannot drift from the API.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
