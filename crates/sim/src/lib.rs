//! dt-sim: the simulated Petoi Bittle.
pub mod error;
pub mod physics;
pub mod robot;
pub mod servo;
