//! # ultraspot-tests
//!
//! Multi-agent, multi-process tests on localhost live in `tests/tests/`; this library will hold
//! their shared harness (starting `ultraspot agent` processes on loopback, collecting their
//! events, tearing them down by process id).
