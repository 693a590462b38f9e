//! umesh-laplace: Laplacians of triangle meshes and the Laplacian
//! reparameterization of Nicolet et al. 2021 (*Large Steps in Inverse
//! Rendering of Geometry*), which the micro-mesh optimizer uses for both the
//! base offsets and the displacements (Dou et al. 2024, Eq. 2, 5, 10).
//!
//! # The matrices
//!
//! `L = D − W` in large-steps' convention (so that λ values carry over from
//! the paper and its code): not halved, no mass matrix, positive
//! semidefinite.
//! - [`Weights::Uniform`]: `w_ij = 1` once per distinct edge, `D_ii` the valence.
//! - [`Weights::Cotangent`]: `w_ij = cot α_ij + cot β_ij`, the angles opposite
//!   edge ij (one term on a boundary edge; every incident face adds its term
//!   on a non-manifold edge). Each face's cotangents come from its side
//!   lengths, `cot A = (b² + c² − a²) / (4·area)`, with the area by Heron's
//!   formula clamped as large-steps does, `area = sqrt(max(s(s−a)(s−b)(s−c),
//!   1e-12))`. Obtuse angles give negative weights, which is correct (the
//!   cotangent Laplacian is the P1 finite-element stiffness matrix and stays
//!   positive semidefinite); a zero-area triangle gets the clamped area
//!   instead of an infinite weight, so `I + λL` stays positive definite but
//!   can be badly conditioned — clean such faces first
//!   (`umesh_core::cleanup`).
//!
//! The system matrix is `A = I + λL` ([`Form::Lambda`]) or
//! `A = (1 − α)I + αL` ([`Form::Alpha`], α ∈ [0, 1)). A vertex no face
//! references gets the identity row.
//!
//! # Key design decision
//!
//! The sparsity pattern, the symbolic Cholesky analysis (faer's AMD
//! ordering, elimination tree, supernodes) and every buffer are built once
//! per topology in [`Reparam::new`]; [`Reparam::refactor`] refills the
//! values in place from new positions and refactors numerically. The
//! numeric factorization and the solves are our own (module `supernodal`):
//! they run disjoint subtrees of the elimination tree concurrently, where
//! faer's go supernode by supernode and its parallel variants are slower on
//! these meshes (BENCHMARKS.md).
//!
//! A solve is bound by reading the factor (45M entries at 538k vertices),
//! so [`Precision::Single`] keeps the factor in `f32` after factorizing in
//! `f64` and solves in `f32`: about 0.7× the time and half the factor's
//! memory, for solves accurate to about `1e-7` relative (the optimizer's
//! micro-mesh solves; BENCHMARKS.md, session 16).
//!
//! # Example
//!
//! ```
//! use umesh_laplace::{Form, Reparam, ReparamParams, Weights};
//!
//! let mesh = umesh_core::sample::icosphere(4);
//! let params = ReparamParams { weights: Weights::Cotangent, form: Form::Lambda(10.0), ..Default::default() };
//! let mut reparam = Reparam::new(&mesh, &params).unwrap();
//! let x: Vec<f64> = (0..mesh.vertex_count() * 3).map(|i| (i as f64 * 0.1).sin()).collect();
//! let mut u = vec![0.0; x.len()];
//! reparam.to_differential(&x, 3, &mut u);      // u = A x
//! reparam.from_differential(&mut u, 3).unwrap(); // u = A⁻¹ u = x
//! assert!(u.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-9));
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod laplacian;
mod reparam;
mod supernodal;

pub use laplacian::{Pattern, Weights, edge_weights, laplacian};
pub use reparam::{Form, Precision, Reparam, ReparamParams};
pub use supernodal::SolveScratch;

/// What can go wrong building or factorizing a reparameterization.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// The matrix is not numerically positive definite; `column` is the
    /// vertex (original numbering) whose pivot was not positive.
    #[error("the matrix is not positive definite: non-positive pivot at column {column}")]
    NotPositiveDefinite {
        /// Offending column (vertex id).
        column: usize,
    },
    /// λ is negative or not finite.
    #[error("λ must be finite and ≥ 0, got {lambda}")]
    Lambda {
        /// The λ given.
        lambda: f64,
    },
    /// α is outside `[0, 1)`.
    #[error("α must be in [0, 1), got {alpha}")]
    Alpha {
        /// The α given.
        alpha: f64,
    },
    /// The mesh passed to `refactor` does not have the topology of the one
    /// the reparameterization was built for.
    #[error("positions for {got} vertices, but the reparameterization has {expected}")]
    TopologyMismatch {
        /// Vertices of the original mesh.
        expected: usize,
        /// Vertices given.
        got: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} has an index out of range")]
    IndexOutOfRange {
        /// The face.
        face: usize,
    },
    /// A vertex position is NaN or infinite.
    #[error("vertex {vertex} has a non-finite position")]
    NonFiniteVertex {
        /// The vertex.
        vertex: usize,
    },
    /// The last refactorization failed, so there is no factor to solve
    /// with; a successful `refactor` makes the solver usable again.
    #[error(
        "no valid factor: the last refactorization failed (refactor successfully before solving)"
    )]
    NotFactored,
    /// Data of the wrong length was passed to a solve or product.
    #[error("expected {expected} values ({rows} rows × {columns} columns), got {got}")]
    Length {
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
        /// Rows (vertices).
        rows: usize,
        /// Columns.
        columns: usize,
    },
    /// faer failed for another reason (out of memory, index overflow).
    #[error("sparse factorization failed: {0}")]
    Factorization(String),
}
