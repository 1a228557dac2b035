//! The thin async driver around the cores: Zenoh in, Zenoh out, timers.
//!
//! - [`triggers`]: the trigger task that fires armed edges on the common clock.

pub mod triggers;
