//! planguard-plan.
