//! planguard-data.
