//! The learning side (see docs/ARCHITECTURE.md, 'The regressions'): datasets normalized onto the
//! template, the three regressions (Generic, Per-Spec, Personal), the kernels that personalize
//! them, the model file, and the paper's evaluation protocol.

pub mod cg;
pub mod data;
pub mod eval;
pub mod figures;
pub mod file;
pub mod kernel;
pub mod manifest;
pub mod personal;
pub mod regress;
mod target;
pub mod train;
