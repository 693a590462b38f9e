//! umesh-opt: the optimizer side of micro-mesh construction (Dou et al.
//! 2024) and the construction pipeline as a library call
//! ([`construct`]: clean → normalize → construct → back to input units).
//! So far it holds the first-order optimizers, the learning-rate schedules
//! and the pipeline over the staged method; the losses and the
//! differentiable loop come with their issue. Evaluation is not here: it
//! lives in `umesh-eval`, which depends on no construction crate.
//!
//! # Key design decision
//!
//! Optimizers keep their moment estimates in `f64` and update caller-owned
//! `f64` parameter slices in place: one optimizer value per parameter
//! tensor, so that UniformAdam's single maximum (Nicolet et al. 2021) spans
//! exactly that tensor — all base offsets, or all displacements.
//!
//! # Example
//!
//! ```
//! use umesh_opt::{Optimizer, UniformAdam};
//!
//! // Minimize Σ (x − 3)² from x = 0.
//! let mut x = vec![0.0; 4];
//! let mut opt = UniformAdam::new(x.len(), 0.1);
//! for _ in 0..500 {
//!     let g: Vec<f64> = x.iter().map(|v| 2.0 * (v - 3.0)).collect();
//!     opt.step(&mut x, &g);
//! }
//! assert!(x.iter().all(|v| (v - 3.0).abs() < 1e-2));
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

pub mod diff;
pub mod losses;
mod optim;
pub mod pipeline;
mod schedule;
pub mod select;

pub use diff::{
    Checkpoint, DiffError, DiffParams, Hooks, ImageLoss, Init, SaveCheckpoint, ShadingFit,
    SolvePrecision, optimize, optimize_with,
};
pub use optim::{Adam, Optimizer, OptimizerState, UniformAdam};
pub use pipeline::{
    BoundaryChoice, BoundaryMode, BuildError, BuildParams, BuildReport, Built, Method,
    OptimizationReport, RegularizationChoice, RegularizationMode, Timing, construct,
    construct_with,
};
pub use schedule::Schedule;
pub use umesh_bake::Directions;
