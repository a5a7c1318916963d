//! planguard-replay: one episode or plan execution as a rerun recording (`.rrd`), so a user can
//! scrub through a failure in the rerun viewer: the robot's links, the cubes and the tables as
//! boxes over time (3-D), every state feature as a time series, the action segments (true,
//! visible and supervisor labels) and the detectors' probabilities and verdicts on the
//! timeline.
//!
//! The flat API:
//! - inputs: [`Input::classify`], [`ReplayRequest`] -> [`build_replay`] -> [`Replay`];
//! - or by hand: [`Replay::from_dataset`], [`Replay::from_execution`],
//!   [`Replay::add_detector_probabilities`];
//! - executions: [`execute_run`] (run N of `planguard run` again), [`ExecutionRecording`]
//!   (one kept on disk);
//! - output: [`write_rrd`], [`read_rrd_summary`] -> [`RrdSummary`] (the `rerun` feature; without
//!   it they return [`ReplayError::RerunDisabled`], which says how to enable it);
//! - geometry: [`robot_boxes`], [`scene_boxes`], [`Box3`].
//!
//! The rerun SDK is behind the optional `rerun` feature because it roughly doubles the
//! dependency tree (about 275 crates, arrow 58 beside the workspace's arrow 60): see
//! docs/replay.md for the measured build cost.

pub mod error;
pub mod recording;
pub mod replay;
pub mod rrd;
pub mod scene;
pub mod source;

pub use error::{ReplayError, Result};
pub use recording::{execute_run, single_run_seed, ExecutionRecording, RECORDING_FORMAT};
pub use replay::{
    resimulate_random, Check, CubeTrack, PoseSource, ProbabilityPoint, Replay, TrackSpan,
};
pub use rrd::{read_rrd_summary, require_rerun, write_rrd, RrdSummary, RERUN_ENABLED};
pub use scene::{quaternion, robot_boxes, scene_boxes, Box3, RobotPose};
pub use source::{build_replay, Input, ReplayRequest};
