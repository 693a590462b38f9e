//! umesh-raster: the renderer the optimizer sees the micro-mesh through —
//! a CPU port of the nvdiffrast pipeline (Laine et al. 2020) that Dou et al.
//! 2024 used: hard rasterization, interpolated vertex normals, diffuse
//! spherical-harmonics lighting (Ramamoorthi & Hanrahan 2001), analytic
//! antialiasing, and the backward pass of all of it to vertex positions.
//!
//! Architecture invariant: this crate knows nothing of micro-meshes; it
//! renders triangles.
//!
//! Key decision: the forward image is the hard render plus antialiased
//! silhouette pixels, so training renders and evaluation renders are the
//! same pictures (no soft blur), and the per-pixel triangle ids double as
//! the per-face pixel sets of adaptive level of detail.
//!
//! # Example
//!
//! ```
//! use umesh_core::{Camera, camera::DEFAULT_FOV, glam::Vec3, sample::icosphere};
//! use umesh_raster::{Image, RenderParams, RenderSaved, Renderer, Sh9};
//!
//! let mesh = icosphere(8);
//! let renderer = Renderer::new(&mesh);
//! let camera = Camera::framing(Vec3::Z, 1.0, DEFAULT_FOV);
//! let params = RenderParams { width: 64, height: 64, ..Default::default() };
//! let (mut saved, mut image) = (RenderSaved::default(), Image::default());
//! renderer.forward(&mesh.positions, &camera, &Sh9::default_environment(), &params, &mut saved, &mut image);
//! assert!(image.data[32 * 64 + 32].x > 0.1); // the sphere fills the centre
//! assert_eq!(image.data[0], Vec3::ZERO); // the corner is background
//! ```
//!
//! Several views of one pose share its vertex normals: prepare the
//! geometry once, render and differentiate each view against it, and take
//! the summed gradients to the positions once.
//!
//! ```
//! use umesh_core::{Camera, camera::DEFAULT_FOV, glam::Vec3, sample::icosphere};
//! use umesh_raster::{
//!     BackwardScratch, Geometry, GeometryGrad, Image, RenderParams, RenderSaved, Renderer, Sh9,
//!     l2_loss,
//! };
//!
//! let mesh = icosphere(8);
//! let renderer = Renderer::new(&mesh);
//! let (sh, params) = (Sh9::default_environment(), RenderParams { width: 64, height: 64, ..Default::default() });
//! let reference = Image::filled(64, 64, Vec3::splat(0.3));
//! let (mut geometry, mut sums) = (Geometry::default(), GeometryGrad::default());
//! let (mut saved, mut image, mut d_image) = (RenderSaved::default(), Image::default(), Vec::new());
//! let mut scratch = BackwardScratch::default();
//! renderer.prepare(&mesh.positions, &mut geometry);
//! sums.clear(&geometry);
//! for dir in [Vec3::Z, Vec3::X, -Vec3::Y] {
//!     let camera = Camera::framing(dir, 1.0, DEFAULT_FOV);
//!     renderer.forward_prepared(&geometry, &camera, &sh, &params, &mut saved, &mut image);
//!     l2_loss(&image, &reference, &mut d_image);
//!     renderer.backward_prepared(&saved, &geometry, &d_image, &mut scratch, &mut sums)?;
//! }
//! let mut grad = vec![Vec3::ZERO; mesh.vertex_count()];
//! renderer.geometry_backward(&geometry, &sums, &mut scratch, &mut grad)?;
//! assert!(grad.iter().any(|g| *g != Vec3::ZERO));
//! # Ok::<(), umesh_raster::BackwardError>(())
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod lanes;
pub mod occlusion;
pub mod raster;
mod render;
pub mod sh;

pub use occlusion::{ClusterBounds, Facings, Occluders};
pub use raster::{
    Cull, EMPTY, EdgeMesh, Facing, Frame, Projected, RasterTimes, Rasterizer, project_into,
    rasterize_reference,
};
pub use render::{
    BackwardError, BackwardScratch, ForwardTimes, Geometry, GeometryGrad, Image, RenderParams,
    RenderSaved, Renderer, l1_loss, l2_loss,
};
pub use sh::Sh9;
