//! `--decode`, `--switch-penalty`, `--min-segment`: how the Action Model's window votes become
//! per-step labels, shared by `planguard segment` and `planguard learn` (one flag set, one
//! default, one meaning). The default is the paper's vote, unchanged.

use anyhow::bail;
use clap::Args;
use planguard_nn as nn;

/// The decoding flags.
#[derive(Args, Debug, Clone)]
pub(crate) struct DecodeArgs {
    /// How steps are labelled from the window votes: vote (each step on its own, the paper) or
    /// viterbi (the best label path under --switch-penalty; fewer short spurious segments).
    #[arg(long, value_enum, default_value_t = DecodeArg::Vote)]
    pub decode: DecodeArg,
    /// With --decode viterbi: the cost of one label change, in nats of summed log vote share
    /// (0 = the vote; choose it on validation data, docs/models.md "Decoding").
    #[arg(long)]
    pub switch_penalty: Option<f64>,
    /// Merge segments shorter than this many steps into the neighbour whose label got more votes
    /// over them (0 = off; applied after --decode).
    #[arg(long, default_value_t = 0)]
    pub min_segment: usize,
}

/// `--decode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum DecodeArg {
    /// The per-step vote.
    Vote,
    /// Viterbi with a switching penalty.
    Viterbi,
}

impl DecodeArgs {
    /// The library's decoding; a penalty without Viterbi, or Viterbi without a penalty, is an
    /// error naming the flag.
    pub fn decoding(&self) -> anyhow::Result<nn::Decoding> {
        let method = match (self.decode, self.switch_penalty) {
            (DecodeArg::Vote, Some(_)) => {
                bail!("--switch-penalty is only used by --decode viterbi")
            }
            (DecodeArg::Viterbi, None) => {
                bail!("--decode viterbi needs --switch-penalty P (e.g. 16; docs/models.md \"Decoding\")")
            }
            (DecodeArg::Vote, None) => nn::DecodeMethod::Vote,
            (DecodeArg::Viterbi, Some(_)) => nn::DecodeMethod::Viterbi,
        };
        let d = nn::Decoding {
            method,
            switch_penalty: self.switch_penalty.unwrap_or(0.0),
            min_segment: self.min_segment,
        };
        if let Err(e) = d.validate() {
            bail!("--switch-penalty: {e}");
        }
        Ok(d)
    }
}
