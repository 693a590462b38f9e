//! umesh-subdiv: the micro-mesh's tessellation, as a differentiable map
//! from base positions, offsets and displacements to the triangles that are
//! rendered (Dou et al. 2024, §3.1, Eq. 4).
//!
//! A micro-vertex `m` with barycentric weights `b = (w, u, v) / 2^L` in base
//! face `(i, j, k)` sits at
//!
//! ```text
//! P_m = Σ b (V + O) + (Σ b N) · d_m        (V^ℓ = S^ℓ (V + O) + (S^ℓ N) ⊙ D^ℓ)
//! ```
//!
//! — 1-to-4 subdivision without vertex update is the sparse operator `S`
//! (3 weights per row, [`Subdivision`]); directions are interpolated
//! linearly and not renormalized, NVIDIA's model, so that value 0 and value 1
//! bound an exact prismoid per face. The backward is `∂/∂O = Sᵀ g` and
//! `∂/∂d_m = ⟨(S N)_m, g_m⟩` ([`Tessellation::backward`]); the directions are
//! detached (docs/conventions.md).
//!
//! Key decision: everything that depends only on the level assignment (the
//! numbering, `S` and `Sᵀ`, the index buffer) is built once in
//! [`Tessellation::new`]; [`Tessellation::forward`] and
//! [`Tessellation::backward`] write into caller-owned buffers and allocate
//! nothing.
//!
//! # Example
//!
//! ```
//! use umesh_core::{glam::Vec3, sample::icosphere, validate, vertex_normals, TriMesh};
//! use umesh_subdiv::{Saved, Tessellation};
//!
//! let base = icosphere(2);
//! let tess = Tessellation::uniform(&base, 3).unwrap();
//! let normals = vertex_normals(&base);
//! let d = vec![0.01f32; tess.vertex_count()];
//! let mut saved = Saved::default();
//! let mut positions = vec![Vec3::ZERO; tess.vertex_count()];
//! tess.forward(&base.positions, &normals, &d, &mut saved, &mut positions);
//! let micro = TriMesh::new(positions, tess.triangles().to_vec());
//! assert!(validate(&micro).is_watertight());
//! assert_eq!(micro.face_count(), base.face_count() * 64);
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod levels;
mod tessellate;

pub use levels::{init_new_displacements, repair_levels, repair_levels_on, resample};
pub use tessellate::{Saved, Subdivision, Tessellation};
