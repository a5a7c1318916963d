//! The words every planguard crate uses for labelled steps, in one place.
//!
//! - [`Span`]: steps `start..end` of an episode;
//! - [`LabeledSpan`]: one maximal run of one label (an action fragment when the labels are
//!   actions), and [`label_runs`], which cuts a per-step label sequence into them;
//! - [`Stage`]: where a step lies inside its action fragment (the paper's start, middle and end
//!   stages, section 3.4).
//!
//! Why a crate of its own: the dataset crate (`planguard-data`) owns this vocabulary and
//! re-exports it, but the networks (`planguard-nn`) must speak it too without depending on
//! arrow and parquet. Both depend on this crate, so there is one `Stage` and one span type
//! rather than one per crate.

mod span;
mod stage;

pub use span::{label_runs, LabeledSpan, Span};
pub use stage::Stage;
