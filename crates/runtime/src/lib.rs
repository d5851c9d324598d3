//! dt-runtime: the `no_std` runtime that parses `.tdt` blobs and runs the compressed decision
//! transformer on a robot's own computer.
//!
//! Not built yet: this crate is the subject of the runtime issue. It depends on no workspace
//! crate and, without its `std` feature, on no std (see ARCHITECTURE.md).
#![no_std]
