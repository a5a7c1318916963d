//! planguard-nn: the paper's two networks and how they are learned.
//!
//! * [`ActionModel`] (section 3.2): a bidirectional LSTM over sliding windows whose per-window
//!   labels are turned into per-step labels by a vote ([`TrainedActionModel::label_steps`]).
//! * [`DetectModel`] (section 3.4): a transformer encoder binary classifier, pre-trained with
//!   MAML ([`MamlTrainer`], true second-order meta-gradient or first-order) on tasks drawn from
//!   the C x 3 [`Stage`] categories, then fine-tuned per action into a [`Detector`].
//! * Segmentation metrics ([`frame_accuracy`], [`edit_score`], [`f1_at_overlap`]).
//!
//! Every network is a pure function of a [`ParamSet`] (see [`Functional`]), which is what makes
//! MAML's inner loop possible; all randomness goes through the seeded [`Rng`].

mod action;
mod data;
mod detect;
mod error;
mod layers;
mod params;
mod rng;

pub use action::{
    train_action_model, vote, ActionModel, ActionModelConfig, ActionTrainConfig, EpochReport,
    LabeledSequence, TrainedActionModel,
};
pub use data::{check_finite, pad_to, resample, window_starts, Normalizer, Sequence, Window};
pub use detect::{DetectModel, DetectModelConfig};
pub use error::{NnError, Result};
pub use layers::{layer_norm, linear, softmax_last, Activation, Functional, Loss, Mlp};
pub use params::{
    axpy, dot, flatten, global_norm, init_params, scale, value_and_grad, Adam, Init, ParamSet,
    ParamSpec,
};
pub use rng::Rng;
