//! dt-expert: expert gaits from leg inverse kinematics, gait selection, demonstration
//! collection and the MCAP episode writer and reader.
//!
//! Not built yet: this crate is the subject of the expert-gaits issue. It will depend on
//! dt-sim and mcap only (see ARCHITECTURE.md).
