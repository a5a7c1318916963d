//! planguard-eval.
