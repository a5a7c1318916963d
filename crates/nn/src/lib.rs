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

mod action;
mod anomaly;
mod conformal;
mod data;
mod decode;
mod detect;
mod detector;
mod error;
mod fastmath;
mod fused;
mod infer;
mod io;
mod layers;
mod lstm_cell;
mod lstm_layer;
mod maml;
mod matmul;
mod metrics;
mod params;
mod pretrain;
mod rng;
mod runtime;
mod stages;
mod view;

pub use action::{
    train_action_model, vote, ActionModel, ActionModelConfig, ActionTrainConfig, EpochReport,
    LabeledSequence, TrainedActionModel,
};
pub use anomaly::{train_anomaly_model, AnomalyConfig, AnomalyModel, AnomalyModelData};
pub use conformal::{conformal_score_threshold, conformal_threshold};
pub use data::{check_finite, pad_to, resample, window_starts, Normalizer, Sequence, Window};
pub use decode::{
    argmax_steps, decode_votes, merge_short_segments, viterbi, vote_counts, vote_log_shares,
    DecodeMethod, Decoding,
};
pub use detect::{DetectModel, DetectModelConfig};
pub use detector::{
    fine_tune, fine_tune_set, fine_tune_set_grouped, fine_tune_weighted, group_weights, Detector,
    FineTuneConfig, FineTuneCurve, LabeledWindow, Verdict, WindowGroup,
};
pub use error::{NnError, Result};
pub use fastmath::{exp_f32, sigmoid as fast_sigmoid, sigmoid_f32, tanh as fast_tanh, tanh_f32};
pub use io::{
    load_action_model, load_detect_model, load_detector, save_action_model, save_detect_model,
    save_detector, MetaDetectModel, CONFIG_FILE, FORMAT_VERSION, WEIGHTS_FILE,
};
pub use layers::{gelu, layer_norm, linear, softmax_last, Activation, Functional, Loss, Mlp};
pub use maml::{
    accuracy, adapt, adapt_path, adapted_accuracy, hessian_vector_product, meta_gradient,
    outer_loss, task_loss, MamlConfig, MamlTrainer, MetaGradient, Task,
};
pub use metrics::{
    edit_score, f1_at_overlap, frame_accuracy, segmentation_scores, segments, Segment,
    SegmentationScores,
};
pub use params::{
    axpy, dot, flatten, global_norm, init_params, scale, value_and_grad, Adam, AdamState, Init,
    ParamSet, ParamSpec,
};
pub use pretrain::{pretrain_detect_model, MetaValidation, PretrainConfig};
pub use rng::Rng;
pub use runtime::{matmul_threads, set_single_threaded, tune_allocator, worker_threads};
pub use stages::{
    stage_window, stage_windows, windows_tensor, FailedEnds, Fragment, Stage, StageCategories,
    TaskSampler,
};
pub use view::InputView;
