//! umesh-core: the vocabulary every other umesh crate speaks.
//!
//! It holds plain data and pure functions on it: the triangle mesh
//! ([`TriMesh`]), its validation ([`validate()`]) and cleanup ([`cleanup()`]),
//! derived topology as explicit values ([`EdgeTopology`], [`VertexRings`]),
//! normalization to unit scale ([`Normalization`]), the built-in sample mesh
//! ([`sample`]) and a zoo of tiny, nasty meshes that every mesh algorithm is
//! tested on ([`zoo`]). It does no I/O: files are `umesh-io`'s business.
//!
//! # Conventions
//!
//! These hold across the whole workspace (docs/conventions.md):
//!
//! - Right-handed, y-up world; counter-clockwise triangles are front faces.
//! - Indices are `u32`; geometry is `f32` ([`glam::Vec3`]); reductions where
//!   accuracy matters (areas, volumes, solves) run in `f64`.
//! - A triangle `[v0, v1, v2]` has corners **W = v0, U = v1, V = v2**, and
//!   edges e0 = {v0, v1}, e1 = {v1, v2}, e2 = {v2, v0}: edge `k` of a face
//!   runs from corner `k` to corner `(k + 1) % 3`.
//! - A micro-vertex at subdivision level L has integer coordinates `(u, v)`,
//!   `w = 2^L − u − v`, and barycentric weights `(w, u, v) / 2^L`.
//! - Images: row 0 at the top, pixel centres at `+0.5`, linear RGB in memory.
//!
//! # Example
//!
//! ```
//! use umesh_core::{cleanup, validate, zoo, CleanupParams};
//!
//! let cube = zoo::cube();
//! let report = validate(&cube);
//! assert!(report.is_watertight());
//! assert_eq!(report.genus, Some(0));
//!
//! let mut mesh = zoo::duplicated_vertices();
//! let fixed = cleanup(&mut mesh, &CleanupParams::default());
//! assert!(fixed.vertices_welded > 0);
//! assert!(validate(&mesh).is_watertight());
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

pub mod camera;
mod cleanup;
mod dsu;
mod lists;
mod mesh;
pub mod micro;
mod normalize;
pub mod rng;
pub mod sample;
pub mod shell;
mod topology;
mod validate;
pub mod zoo;

pub use camera::Camera;
pub use cleanup::{CleanupParams, CleanupReport, cleanup, make_manifold, weld};
pub use dsu::DisjointSets;
pub use glam::{self, DVec3, Vec3};
pub use lists::Lists;
pub use mesh::{Aabb, TriMesh};
pub use micro::{LevelError, MicroTopology, MicroVertex};
pub use normalize::Normalization;
pub use rng::SplitMix64;
pub use shell::MicroMesh;
pub use topology::{EdgeTopology, NONE, VertexRings, vertex_normals};
pub use validate::{ValidationReport, validate};

/// Progress callback of long library calls: `(stage, done, total)`, called
/// from any thread; `done` never exceeds `total` and rises within a stage.
/// The CLI draws it as a bar on a terminal; library users may pass
/// `&|_, _, _| {}`.
pub type Progress<'a> = &'a (dyn Fn(&str, u64, u64) + Sync);
