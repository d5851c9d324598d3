//! The speed measurements `tinydt bench` prints for BENCHMARKS.md, with the baselines each is
//! set against in the same run.

mod python;
pub mod runtime;
pub mod sim;
pub mod train;

pub use python::python_bench;
