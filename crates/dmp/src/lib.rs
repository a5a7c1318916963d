//! planguard-dmp.
