//! dt-expert: expert gaits from leg inverse kinematics, gait selection, demonstration
//! collection and the MCAP episode writer and reader.

mod error;
pub mod expert;
pub mod gait;
pub mod kinematics;

pub use error::ExpertError;
pub use expert::{Command, Expert};
pub use gait::{Gait, GaitKind};
pub use kinematics::{bittle_legs, Leg, LegSolution};
