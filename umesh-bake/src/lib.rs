//! umesh-bake: the staged micro-mesh construction (Maggiordomo et al. 2023
//! and NVIDIA's toolkit do the same steps): decimate to a base mesh, take
//! per-vertex directions, cast every micro-vertex along its direction onto
//! the original surface, fit direction bounds and quantize. It is the fast
//! mode of `umesh build` and the in-tree baseline of every quality claim,
//! and the differentiable optimizer starts from its output.
//!
//! Directions are the base mesh's area-weighted vertex normals, interpolated
//! linearly (not renormalized) across faces (DESIGN.md §4). A micro-vertex
//! at `p = lerp(V)` with direction `n = lerp(N)` takes the nearest hit of
//! the line `p + s·n` within `|s|·|n| ≤ bound_factor · ℓ` (ℓ the mean edge
//! length of its base face); with no hit it takes the projection of the
//! surface's closest point onto the line, clamped to the same bound. `|d|`
//! never exceeds `2 · bound_factor · ℓ`, even where interpolated directions
//! nearly cancel.
//!
//! # Example
//!
//! ```
//! use umesh_bake::{StagedParams, build_staged};
//! use umesh_core::sample::noisy_sphere;
//!
//! let input = noisy_sphere(16, 1);
//! let out = build_staged(&input, &StagedParams { ratio: 16.0, level: 2, ..Default::default() }, &|_, _, _| {}).unwrap();
//! assert_eq!(out.micro.topology.levels().len(), out.decimation.faces);
//! let (volume, inverted) = out.micro.shell_volume();
//! assert!(volume > 0.0 && inverted == 0);
//! ```
#![deny(missing_docs)]

mod decimate;
mod surface;

pub use decimate::{DecimateReport, decimate};
pub use surface::{Surface, closest_on_triangle};

use glam::Vec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use umesh_core::{LevelError, MicroMesh, MicroTopology, TriMesh, vertex_normals};

/// What can go wrong in staged construction.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BakeError {
    /// A parameter is out of range.
    #[error("{0}")]
    Parameter(String),
    /// Decimation produced no faces.
    #[error("decimation produced an empty base mesh (the input is too small for this ratio)")]
    EmptyBase,
    /// The level assignment is not legal.
    #[error("levels: {0}")]
    Levels(#[from] LevelError),
}

/// Options of [`build_staged`].
#[derive(Clone, Debug, PartialEq)]
pub struct StagedParams {
    /// Input faces per base face.
    pub ratio: f32,
    /// Uniform subdivision level.
    pub level: u8,
    /// Per-base-face levels instead of `level` (must be legal).
    pub levels: Option<Vec<u8>>,
    /// Search distance along a direction, in mean base edge lengths.
    pub bound_factor: f32,
}

impl Default for StagedParams {
    fn default() -> Self {
        Self { ratio: 64.0, level: 4, levels: None, bound_factor: 0.5 }
    }
}

/// The result of [`build_staged`].
#[derive(Clone, Debug)]
pub struct Staged {
    /// The quantized micro-mesh.
    pub micro: MicroMesh,
    /// What decimation achieved.
    pub decimation: DecimateReport,
    /// Micro-vertices that fell back to the closest point.
    pub fallbacks: usize,
    /// Wall time per stage.
    pub timings: Vec<(&'static str, Duration)>,
}

/// Progress callback: `(stage, done, total)`.
pub type Progress<'a> = &'a (dyn Fn(&str, u64, u64) + Sync);

/// Staged construction of a micro-mesh from `input` (normalized, welded
/// and cleaned).
///
/// # Errors
/// Bad parameters, an empty base mesh, or illegal per-face levels.
pub fn build_staged(
    input: &TriMesh,
    params: &StagedParams,
    progress: Progress<'_>,
) -> Result<Staged, BakeError> {
    let mut timings = Vec::new();
    let t = Instant::now();
    progress("decimate", 0, 1);
    let (base, decimation) = decimate(input, params.ratio)?;
    timings.push(("decimate", t.elapsed()));

    let t = Instant::now();
    let levels = match &params.levels {
        Some(l) => l.clone(),
        None => {
            if params.level > umesh_core::micro::MAX_LEVEL {
                return Err(BakeError::Parameter(format!(
                    "level {} is above the maximum 5",
                    params.level
                )));
            }
            vec![params.level; base.face_count()]
        }
    };
    let topology = MicroTopology::new(&base, levels)?;
    let directions = vertex_normals(&base);
    timings.push(("topology", t.elapsed()));

    let t = Instant::now();
    progress("bvh", 0, 1);
    let surface = Surface::new(input);
    timings.push(("bvh", t.elapsed()));

    let t = Instant::now();
    let (d, fallbacks) =
        bake(&base, &directions, &topology, &surface, params.bound_factor, progress);
    timings.push(("bake", t.elapsed()));

    let t = Instant::now();
    let micro = MicroMesh::fit(base, directions, topology, &d);
    timings.push(("quantize", t.elapsed()));
    Ok(Staged { micro, decimation, fallbacks, timings })
}

/// Displacement of every micro-vertex (see the crate docs); returns the
/// displacements and the number of closest-point fallbacks.
#[must_use]
pub fn bake(
    base: &TriMesh,
    directions: &[Vec3],
    topology: &MicroTopology,
    surface: &Surface,
    bound_factor: f32,
    progress: Progress<'_>,
) -> (Vec<f32>, usize) {
    let n = topology.vertex_count();
    let edge_len: Vec<f32> = base
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| base.positions[i as usize]);
            (a.distance(b) + b.distance(c) + c.distance(a)) / 3.0
        })
        .collect();
    // Base vertices have no face of their own in the numbering: use the mean
    // over their incident faces.
    let mut vertex_len = vec![(0.0f32, 0u32); base.vertex_count()];
    for (t, &l) in base.triangles.iter().zip(&edge_len) {
        for &v in t {
            vertex_len[v as usize].0 += l;
            vertex_len[v as usize].1 += 1;
        }
    }
    let done = AtomicU64::new(0);
    let fallbacks = AtomicU64::new(0);
    let chunk = 16_384;
    let mut d = vec![0f32; n];
    d.par_chunks_mut(chunk).enumerate().for_each(|(c, out)| {
        for (j, slot) in out.iter_mut().enumerate() {
            let id = (c * chunk + j) as u32;
            let (corners, w) = topology.weights(id);
            let p =
                corners.iter().zip(&w).map(|(&i, &w)| base.positions[i as usize] * w).sum::<Vec3>();
            let dir =
                corners.iter().zip(&w).map(|(&i, &w)| directions[i as usize] * w).sum::<Vec3>();
            let origin = topology.origin(id);
            let len = if (id as usize) < base.vertex_count() {
                let (s, k) = vertex_len[id as usize];
                if k > 0 { s / k as f32 } else { 0.0 }
            } else {
                edge_len[origin.face as usize]
            };
            let dl = dir.length();
            // The search bound in units of the (unnormalized) direction. Where
            // interpolated directions nearly cancel (sharp creases of CAD
            // surfaces) |n| is small and d would grow without bound, which
            // would blow up the bounds of every neighbouring base vertex:
            // |d| is limited to twice the bound there.
            let bound = bound_factor * len / dl.max(0.5);
            *slot = match surface.nearest_along(p, dir, bound) {
                Some(s) => s,
                None => {
                    fallbacks.fetch_add(1, Ordering::Relaxed);
                    match surface.closest_point(p) {
                        // Projected onto the line and kept within the same
                        // bound: where interpolated directions nearly cancel
                        // the projection would otherwise explode the shell.
                        Some((q, _)) if dl > 1e-6 => {
                            ((q - p).dot(dir) / (dl * dl)).clamp(-bound, bound)
                        }
                        _ => 0.0,
                    }
                }
            };
        }
        let k = done.fetch_add(out.len() as u64, Ordering::Relaxed) + out.len() as u64;
        progress("bake", k, n as u64);
    });
    (d, fallbacks.load(Ordering::Relaxed) as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{sample, validate};

    #[test]
    fn baked_sphere_lies_on_the_original() {
        let input = sample::noisy_sphere(32, 5);
        let out = build_staged(
            &input,
            &StagedParams { ratio: 32.0, level: 3, ..Default::default() },
            &|_, _, _| {},
        )
        .unwrap();
        let tess = out.micro.tessellate();
        assert!(validate(&tess).is_watertight());
        let surface = Surface::new(&input);
        let worst = tess
            .positions
            .iter()
            .map(|p| surface.closest_point(*p).unwrap().1.sqrt())
            .fold(0.0, f32::max);
        let diag = input.bounding_box().unwrap().diagonal() as f32;
        assert!(worst < 0.01 * diag, "worst distance {worst}");
        assert!(out.fallbacks < tess.vertex_count() / 20, "{} fallbacks", out.fallbacks);
    }
}
