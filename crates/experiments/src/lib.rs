//! planguard-experiments: the paper's experiments, from nothing to the report.
