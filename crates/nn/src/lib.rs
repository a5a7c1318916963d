//! planguard-nn.
