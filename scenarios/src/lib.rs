//! # ultraspot-scenarios
//!
//! The simulator, the paper's experiments as scenario files, the runner and its reports.
