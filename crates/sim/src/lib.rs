//! planguard-sim.
