//! Learned action controllers (paper, section 3.3): one Dynamic Movement Primitive controller
//! per action label, fitted from that action's demonstration fragments, behind the simulator's
//! [`planguard_sim::ActionController`] interface so they replace the scripted skills.
//!
//! - **Base actions** (`move`, `transport`): a DMP over the base pose `(x, y, yaw)` from the
//!   localisation estimate, tracked by a [`planguard_dmp::UnicycleTracker`]. The motion is cut at
//!   the doorway waypoints of the map ([`planguard_sim::door_route`]) into segments, each fitted
//!   in the frame of its end point: the doorway segments in a frame at the waypoint looking at
//!   the next point, the last one in the frame of the demo's final pose (the approach pose). At
//!   run time each segment runs towards the same frame built from the new map and the new
//!   [`planguard_sim::ActionTargets::base_goal`], so the robot still threads the (fixed) doorway
//!   when the tables move and keeps the demo's final approach to the table. A second DMP over
//!   the torso and arm joints replays the arm motion of the fragment (stowing while carrying),
//!   and the gripper keeps the state it had in the demos (closed with the learned force while
//!   carrying).
//! - **The grip** ([`GripServo`], made by [`LearnedFactory`]): every close command rises until
//!   the finger effort sensors read the demos' typical holding effort, which makes up for a
//!   finger gain weaker than the demos' (the world draws one per episode).
//! - **Arm actions** (`pick`, `place`): the fragment is cut into phases at observable events:
//!   the start of the vertical descent, the gripper event (fingers start closing or opening),
//!   and the start of the lift; e.g. pick = reach, descend, grip, lift. Each phase is a DMP
//!   over torso + 7 arm joints whose goal comes from inverse kinematics of the gripper pose the
//!   demos had at the end of that phase, expressed relative to the object (the planned cube for
//!   pick, the place point for place). The gripper command switches at the event phase.
//!
//! Learning input is a [`FragmentSet`]: per label, [`ActionFragment`]s with times, state rows,
//! feature names and the targets the action had in its demo. Build it from simulator records
//! ([`fragments_from_records`]) or from a planguard-data dataset with truth or segmented labels
//! ([`fragments_from_dataset`]), then [`LearnedControllers::fit`]. Save with
//! [`LearnedControllers::save_json`] (versioned JSON) and run with [`LearnedFactory`].

mod arm;
mod base;
mod config;
mod error;
mod fragments;
mod grip;
mod model;
mod reapproach;

pub use arm::{ArmController, ArmModel, ArmPhase, ObjectKind, RelativePose};
pub use base::{BaseController, BaseModel, BaseProgress, BaseSegment, SegmentFrame};
pub use config::{ControllersConfig, GRIP_FEEDBACK_QUANTILE, MAX_GRIP_FORCE, TURN_IN_PLACE_SPEED};
pub use error::{ControllersError, Result};
pub use fragments::recorded_draw;
pub use fragments::{
    fragments_from_dataset, fragments_from_episodes, fragments_from_records, ActionFragment,
    FragmentSet, LabelSource,
};
pub use grip::{
    servo_force, GripEstimate, GripServo, GAIN_SAMPLES, HOLDING_OPENING, RESTING_MOTION, SLIP_BOOST,
};
pub use model::{
    ActionModelKind, LearnedController, LearnedControllers, LearnedFactory, CONTROLLERS_FORMAT,
    CONTROLLERS_VERSION,
};
