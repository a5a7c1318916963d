//! planguard-nn: the paper's two networks and how they are learned.
//!
//! * [`ActionModel`] (section 3.2): a bidirectional LSTM over sliding windows whose per-window
//!   labels are turned into per-step labels by a vote ([`TrainedActionModel::label_steps`]), or
//!   by a decoding that does not over-segment ([`Decoding`]: Viterbi with a switching penalty,
//!   a minimum segment duration).
//! * [`DetectModel`] (section 3.4): a transformer encoder binary classifier, pre-trained with
//!   MAML ([`MamlTrainer`], true second-order meta-gradient or first-order) on tasks drawn from
//!   the C x 3 [`Stage`] categories, then fine-tuned per action into a [`Detector`].
//! * Segmentation metrics ([`frame_accuracy`], [`edit_score`], [`f1_at_overlap`]).
//!
//! Every network is a pure function of a [`ParamSet`] (see [`Functional`]), which is what makes
//! MAML's inner loop possible; all randomness goes through the seeded [`Rng`].
//!
//! The root holds the paper's nouns and what a pipeline calls. The building blocks sit in their
//! modules: [`layers`] (the functional layers), [`maml`] (the meta-gradient's parts),
//! [`params`] (parameter arithmetic, initialisers, Adam's state), [`decode`] (the vote's
//! pieces), [`stages`] (task sampling), [`fastmath`] (the f32 `exp`/`sigmoid`/`tanh`), [`io`]
//! (the model files' names and version) and [`runtime`] (thread and allocator tuning).

mod action;
mod anomaly;
mod conformal;
mod data;
pub mod decode;
mod detect;
mod detector;
mod error;
pub mod fastmath;
mod fused;
mod infer;
pub mod io;
pub mod layers;
mod lstm_cell;
mod lstm_layer;
pub mod maml;
mod matmul;
mod metrics;
pub mod params;
mod pretrain;
mod rng;
pub mod runtime;
pub mod stages;
mod view;

pub use action::{
    train_action_model, vote, ActionModel, ActionModelConfig, ActionTrainConfig, EpochReport,
    LabeledSequence, TrainedActionModel,
};
pub use anomaly::{train_anomaly_model, AnomalyConfig, AnomalyModel, AnomalyModelData};
pub use conformal::{conformal_score_threshold, conformal_threshold};
pub use data::{check_finite, pad_to, resample, window_starts, Normalizer, Sequence, Window};
pub use decode::{viterbi, DecodeMethod, Decoding};
pub use detect::{DetectModel, DetectModelConfig};
pub use detector::{
    fine_tune, fine_tune_set, fine_tune_set_grouped, fine_tune_weighted, group_weights, Detector,
    DetectorVerdict, FineTuneConfig, FineTuneCurve, LabeledWindow, WindowGroup,
};
pub use error::{NnError, Result};
pub use io::{
    load_action_model, load_detect_model, load_detector, save_action_model, save_detect_model,
    save_detector, MetaDetectModel,
};
pub use layers::{Functional, Loss};
pub use maml::{accuracy, adapt, MamlConfig, MamlTrainer, MetaGradient, Task};
pub use metrics::{
    edit_score, f1_at_overlap, frame_accuracy, segmentation_scores, SegmentationScores,
};
pub use params::{flatten, init_params, value_and_grad, Adam, ParamSet, ParamSpec};
pub use planguard_vocab::{label_runs, LabeledSpan, Span, Stage};
pub use pretrain::{pretrain_detect_model, MetaValidation, PretrainConfig};
pub use rng::Rng;
pub use stages::{stage_window, stage_windows, FailedEnds, Fragment, StageCategories};
pub use view::InputView;
