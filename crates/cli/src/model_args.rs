//! The Detect Model's sizes and pre-training categories, shared by `planguard learn` and
//! `planguard train detect-model` (one flag set, one default, one meaning).

use clap::Args;

/// Transformer sizes and where failed random executions' end stages go in pre-training.
#[derive(Args, Debug, Clone)]
pub(crate) struct DetectModelArgs {
    /// Detect Model: transformer width.
    #[arg(long, default_value_t = 64)]
    pub d_model: usize,
    /// Detect Model: attention heads.
    #[arg(long, default_value_t = 4)]
    pub heads: usize,
    /// Detect Model: encoder layers.
    #[arg(long, default_value_t = 2)]
    pub layers: usize,
    /// Detect Model: feed-forward width.
    #[arg(long, default_value_t = 128)]
    pub ff: usize,
    /// Detect Model: where the end stages of failed random executions go in the pre-training
    /// categories: own (a category of their own per action: the measured best, docs/models.md),
    /// excluded (the end stage is a successful end, as the paper words it) or mixed (with the
    /// successful ends, as before).
    #[arg(long, value_enum, default_value_t = FailedEndsArg::Own)]
    pub failed_ends: FailedEndsArg,
}

/// `--failed-ends`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum FailedEndsArg {
    /// A category of their own per action.
    Own,
    /// Left out of the end categories.
    Excluded,
    /// With the successful ends.
    Mixed,
}

impl From<FailedEndsArg> for planguard_nn::FailedEnds {
    fn from(a: FailedEndsArg) -> Self {
        match a {
            FailedEndsArg::Own => planguard_nn::FailedEnds::OwnCategory,
            FailedEndsArg::Excluded => planguard_nn::FailedEnds::Excluded,
            FailedEndsArg::Mixed => planguard_nn::FailedEnds::Mixed,
        }
    }
}
