//! umesh-bake: the staged micro-mesh construction (Maggiordomo et al. 2023
//! and NVIDIA's toolkit do the same steps): decimate to a base mesh, take
//! per-vertex directions, cast every micro-vertex along its direction onto
//! the original surface, fit direction bounds and quantize. It is the fast
//! mode of `umesh build` and the in-tree baseline of every quality claim,
//! and the differentiable optimizer starts from its output.
//!
//! Directions are the base mesh's maximum-visibility directions (or its
//! area-weighted vertex normals), interpolated linearly (not renormalized)
//! across faces (docs/conventions.md). A micro-vertex
//! at `p = lerp(V)` with direction `n = lerp(N)` takes the nearest hit of
//! the line `p + s·n` within `|s|·|n| ≤ bound_factor · ℓ` (ℓ the mean edge
//! length of its base face) on a face of the original that faces along `n`
//! (as micromesh-tools filters its hits); with no hit it takes the projection of the
//! surface's closest point onto the line, clamped to the same bound. `|d|`
//! never exceeds `2 · bound_factor · ℓ`, even where interpolated directions
//! nearly cancel. After the bounds are fitted, every micro-vertex is cast
//! once more along its line in the file's model, `lerp(bottom) +
//! t · lerp(top − bottom)` ([`rebake_on_shell_lines`]): quantizing the
//! first hit onto that line would move it off the surface wherever the
//! bounds vary across a face.
//!
//! Inverted prismoids (the shell's top folded over its bottom, where the
//! corners' directions lean far from a face) are then repaired where one
//! corner's bounds can be widened so that none of its faces stays or
//! becomes inverted and its re-cast micro-vertices all land on the surface
//! inside the shell.
//!
//! Last, the micro-mesh is pulled onto the input vertices it misses most
//! (farther from it than twice the 99th percentile of all input vertices'
//! distances: sharp creases, narrow ridges and grooves that every
//! micro-vertex steps over when cast along its line). For each, farthest
//! first, up to three micro-vertices around the nearest micro-triangle move
//! along their lines toward it, each move kept only if it brings the
//! micro-mesh at least 10 % closer to that vertex, leaves the moved
//! micro-vertex no farther from the input surface than that, and puts no
//! other input vertex nearby beyond the outlier limit. It lowers the
//! largest distance on 8 of the 11 dataset meshes, by up to half, with
//! PSNR unchanged (BENCHMARKS.md).
//!
//! # Example
//!
//! ```
//! use umesh_bake::{StagedParams, build_staged};
//! use umesh_core::sample::noisy_sphere;
//!
//! let input = noisy_sphere(16, 1);
//! let params = StagedParams { ratio: 16.0, level: 2, ..Default::default() };
//! let out = build_staged(&input, &params, &|_, _, _| {}).unwrap();
//! assert_eq!(out.micro.topology.levels().len(), out.decimation.faces);
//! let (volume, inverted) = out.micro.shell_volume();
//! assert!(volume > 0.0 && inverted == 0);
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod decimate;
mod directions;

pub use decimate::{
    Boundaries, DecimateParams, DecimateReport, Parts, Regularization, decimate, decimate_parts,
};
pub use directions::max_visibility_directions;

use glam::Vec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use umesh_core::micro::MAX_LEVEL;
use umesh_core::{
    EdgeTopology, LevelError, Lists, MicroMesh, MicroTopology, Progress, TriMesh, VertexRings,
    vertex_normals,
};
use umesh_query::{Facing, Scratch, Surface};

/// What can go wrong in staged construction.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum BakeError {
    /// The decimation ratio is not a number ≥ 1.
    #[error("the decimation ratio must be a finite number ≥ 1, got {ratio}")]
    Ratio {
        /// The ratio given.
        ratio: f32,
    },
    /// The subdivision level is above [`MAX_LEVEL`].
    #[error("subdivision level {level} is above the maximum {MAX_LEVEL}")]
    Level {
        /// The level given.
        level: u8,
    },
    /// The search bound is not a positive finite number.
    #[error("the search bound must be a positive finite number of base edge lengths, got {bound}")]
    Bound {
        /// The bound given.
        bound: f32,
    },
    /// meshopt refused the vertex data.
    #[error("meshopt refused the vertex data: {reason}")]
    VertexData {
        /// meshopt's reason.
        reason: String,
    },
    /// Decimation produced no faces.
    #[error("decimation produced an empty base mesh")]
    EmptyBase,
    /// Repair left non-manifold elements in the base mesh.
    #[error(
        "decimation left a non-manifold base mesh after repair ({edges} edges, {vertices} vertices)"
    )]
    NonManifoldBase {
        /// Non-manifold edges.
        edges: usize,
        /// Non-manifold vertices.
        vertices: usize,
    },
    /// Per-face levels of the wrong length.
    #[error("{given} per-face levels given for a base mesh of {faces} faces")]
    LevelCount {
        /// Levels given.
        given: usize,
        /// Base faces.
        faces: usize,
    },
    /// The level assignment is not legal.
    #[error("levels: {0}")]
    Levels(#[from] LevelError),
}

/// How base vertices get their displacement directions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Directions {
    /// The direction that every incident face sees best (the centre of the
    /// smallest cap of their normals; [`max_visibility_directions`]):
    /// fewer folded prismoids and a thinner shell (+0.2 to +1.6 dB on the
    /// dev meshes against `Normals`, BENCHMARKS.md).
    #[default]
    MaxVisibility,
    /// Area-weighted vertex normals.
    Normals,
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
    /// Displacement directions of the base vertices.
    pub directions: Directions,
    /// Let decimation drop components it collapses.
    pub allow_dropped_components: bool,
    /// How decimation treats the input's boundaries.
    pub boundaries: Boundaries,
    /// How strongly decimation evens out the base's triangles.
    pub regularization: Regularization,
    /// Pull the micro-mesh onto the input vertices it misses most (sharp
    /// creases, narrow ridges and grooves between micro-vertices; see
    /// the crate docs).
    pub snap_outliers: bool,
}

impl Default for StagedParams {
    fn default() -> Self {
        Self {
            ratio: 64.0,
            level: 4,
            levels: None,
            bound_factor: 0.5,
            directions: Directions::MaxVisibility,
            allow_dropped_components: false,
            boundaries: Boundaries::default(),
            regularization: Regularization::default(),
            snap_outliers: true,
        }
    }
}

impl StagedParams {
    /// Checks every option that can be checked without the mesh.
    ///
    /// # Errors
    /// The first option out of range.
    pub fn validate(&self) -> Result<(), BakeError> {
        if !(self.ratio >= 1.0 && self.ratio.is_finite()) {
            return Err(BakeError::Ratio { ratio: self.ratio });
        }
        if self.level > MAX_LEVEL {
            return Err(BakeError::Level { level: self.level });
        }
        if let Some(&level) = self.levels.iter().flatten().find(|&&l| l > MAX_LEVEL) {
            return Err(BakeError::Level { level });
        }
        if !(self.bound_factor > 0.0 && self.bound_factor.is_finite()) {
            return Err(BakeError::Bound { bound: self.bound_factor });
        }
        Ok(())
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
    /// The input part (connected component) of every base face.
    pub parts: Vec<u32>,
    /// The part of every input face, in the ids of [`Staged::parts`].
    pub input_parts: Vec<u32>,
    /// The first cast's displacement of every micro-vertex, on the lines
    /// `lerp(p) + s · lerp(directions)` of `micro`'s base and directions
    /// (on the input's surface, unquantized).
    pub displacements: Vec<f32>,
    /// Micro-vertices moved onto input vertices the micro-mesh missed.
    pub snapped: usize,
    /// Inverted prismoids before and after their bounds were widened.
    pub widened: Widened,
}

/// Staged construction of a micro-mesh from `input` (normalized, welded
/// and cleaned).
///
/// Progress stages: `"decimate"`, `"bvh"`, `"bake"` (micro-vertices).
/// Timings: `decimate`, `topology`, `bvh`, `bake`, `quantize`, `rebake`,
/// `widen` (where prismoids were inverted), `snap`.
///
/// # Errors
/// Bad parameters (checked before any work), an empty base mesh, or
/// illegal per-face levels.
pub fn build_staged(
    input: &TriMesh,
    params: &StagedParams,
    progress: Progress<'_>,
) -> Result<Staged, BakeError> {
    build_staged_with(input, params, &mut |_| None, progress)
}

/// What [`build_staged_with`]'s level choice sees: the base mesh, its
/// directions, and the first cast of the micro-vertices of the assignment
/// asked for in [`StagedParams`].
#[derive(Clone, Copy, Debug)]
pub struct LevelProbe<'a> {
    /// The base mesh.
    pub base: &'a TriMesh,
    /// The displacement directions.
    pub directions: &'a [Vec3],
    /// The topology that was baked.
    pub topology: &'a MicroTopology,
    /// Its micro-vertices' displacements along `lerp(p) + s · lerp(n)`.
    pub displacements: &'a [f32],
}

/// [`build_staged`] with a second look: after the first cast, `choose`
/// sees it and may return other levels (one per base face, legal), which
/// are baked instead (timing `relevel`) — how adaptive levels of detail
/// are measured on the baked micro-mesh.
///
/// # Errors
/// As [`build_staged`]; also chosen levels of the wrong count or illegal.
pub fn build_staged_with(
    input: &TriMesh,
    params: &StagedParams,
    choose: &mut dyn FnMut(LevelProbe<'_>) -> Option<Vec<u8>>,
    progress: Progress<'_>,
) -> Result<Staged, BakeError> {
    params.validate()?;
    let mut timings = Vec::new();
    let t = Instant::now();
    progress("decimate", 0, 1);
    let decimate_params = DecimateParams {
        ratio: params.ratio,
        allow_dropped_components: params.allow_dropped_components,
        boundaries: params.boundaries,
        regularization: params.regularization,
    };
    let (base, parts, decimation) = decimate_parts(input, &decimate_params)?;
    progress("decimate", 1, 1);
    timings.push(("decimate", t.elapsed()));

    let t = Instant::now();
    let levels = match &params.levels {
        Some(l) if l.len() != base.face_count() => {
            return Err(BakeError::LevelCount { given: l.len(), faces: base.face_count() });
        }
        Some(l) => l.clone(),
        None => vec![params.level; base.face_count()],
    };
    let topology = MicroTopology::new(&base, levels)?;
    let directions = match params.directions {
        Directions::MaxVisibility => max_visibility_directions(&base),
        Directions::Normals => vertex_normals(&base),
    };
    timings.push(("topology", t.elapsed()));

    let t = Instant::now();
    progress("bvh", 0, 1);
    let surface = Surface::with_groups(input, &parts.input);
    let groups = parts.base;
    progress("bvh", 1, 1);
    timings.push(("bvh", t.elapsed()));

    let t = Instant::now();
    let bake = |topology: &MicroTopology| {
        bake_in(
            &base,
            &directions,
            topology,
            &surface,
            Some(&groups),
            params.bound_factor,
            progress,
        )
    };
    let (d, fallbacks) = bake(&topology);
    timings.push(("bake", t.elapsed()));

    let probe =
        LevelProbe { base: &base, directions: &directions, topology: &topology, displacements: &d };
    let (topology, d, fallbacks) = match choose(probe) {
        None => (topology, d, fallbacks),
        Some(levels) => {
            let t = Instant::now();
            if levels.len() != base.face_count() {
                return Err(BakeError::LevelCount {
                    given: levels.len(),
                    faces: base.face_count(),
                });
            }
            let topology = MicroTopology::new(&base, levels)?;
            let (d, fallbacks) = bake(&topology);
            timings.push(("relevel", t.elapsed()));
            (topology, d, fallbacks)
        }
    };

    let t = Instant::now();
    let mut micro = MicroMesh::fit(base, directions, topology, &d);
    let displacements = d;
    timings.push(("quantize", t.elapsed()));

    // Fitting the bounds puts every micro-vertex on a line of the file's
    // model; cast it onto the surface again along that line (+0.2 to
    // +1.4 dB, BENCHMARKS.md).
    let t = Instant::now();
    rebake_in(&mut micro, &surface, Some(&groups));
    timings.push(("rebake", t.elapsed()));

    let t = Instant::now();
    let widened = widen_inverted(&mut micro, &surface, &groups);
    if widened.before > 0 {
        timings.push(("widen", t.elapsed()));
    }

    let t = Instant::now();
    let snapped = if params.snap_outliers {
        let snapped = snap_outliers(&mut micro, input, &surface, &parts.input, &groups);
        timings.push(("snap", t.elapsed()));
        snapped
    } else {
        0
    };
    Ok(Staged {
        micro,
        decimation,
        fallbacks,
        timings,
        parts: groups,
        input_parts: parts.input,
        displacements,
        snapped,
        widened,
    })
}

/// Inverted prismoids before and after [`build_staged`]'s repair.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Widened {
    /// Inverted prismoids of the bake.
    pub before: usize,
    /// Inverted prismoids left.
    pub after: usize,
}

/// How much [`widen_inverted`] may widen one vertex's bounds, in units of
/// their width, at the bottom, the top or both.
const WIDEN_STEPS: [f32; 6] = [0.125, 0.25, 0.5, 1.0, 2.0, 4.0];

/// Moves [`widen_inverted`] casts for, per inverted face.
const WIDEN_TRIES: usize = 6;

/// Passes of [`widen_inverted`] over the faces still inverted.
const WIDEN_PASSES: usize = 3;

/// The base faces whose prismoid has negative volume.
fn inverted_faces(m: &MicroMesh) -> Vec<usize> {
    (0..m.base.face_count()).filter(|&f| m.prismoid_volume(f) < 0.0).collect()
}

/// Repairs inverted prismoids by widening bounds. A prismoid inverts
/// where its corners' directions lean so far from the face (strongly
/// curved, thin parts) that the shell's top folds over its bottom; moving
/// one corner's bottom down or top up (its bounds then still contain every
/// value) changes the prismoids of that corner's faces only. For each
/// inverted face, of the moves of its corners by [`WIDEN_STEPS`] that
/// leave the corner's faces with fewer inverted prismoids and none newly
/// inverted, the [`WIDEN_TRIES`] adding the least shell volume are tried
/// in that order: the micro-vertices on the changed lines are quantized
/// onto them and cast along them again, and the first move whose
/// micro-vertices all land on the surface inside the shell is kept (they
/// may slide along the surface; the rest of the micro-mesh does not
/// move). [`WIDEN_PASSES`] passes over the faces still inverted.
fn widen_inverted(micro: &mut MicroMesh, surface: &Surface, groups: &[u32]) -> Widened {
    let mut inverted = inverted_faces(micro);
    let before = inverted.len();
    if before == 0 {
        return Widened::default();
    }
    let rings = VertexRings::new(&micro.base, &EdgeTopology::new(&micro.base));
    let exact = micro.positions();
    for _ in 0..WIDEN_PASSES {
        let mut left = Vec::new();
        for f in inverted {
            if micro.prismoid_volume(f) >= 0.0 {
                continue;
            }
            left.push(f);
            // Every move that mends a face of the corner's star and inverts
            // none, least added volume first.
            let mut moves: Vec<(f64, usize, f32, f32)> = Vec::new();
            for &v in &micro.base.triangles[f] {
                let v = v as usize;
                let star = rings.faces_of(v);
                let volumes = |m: &MicroMesh| -> Vec<f64> {
                    star.iter().map(|&g| m.prismoid_volume(g as usize)).collect()
                };
                let was = volumes(micro);
                let was_inverted = was.iter().filter(|&&x| x < 0.0).count();
                let (bias, scale) = (micro.bias[v], micro.scale[v]);
                for a in WIDEN_STEPS {
                    for (down, up) in [(a, 0.0), (0.0, a), (a, a)] {
                        micro.bias[v] = bias - down * scale;
                        micro.scale[v] = scale * (1.0 + down + up);
                        let now = volumes(micro);
                        let newly = was.iter().zip(&now).any(|(w, n)| *w >= 0.0 && *n < 0.0);
                        let left = now.iter().filter(|&&x| x < 0.0).count();
                        if !newly && left < was_inverted {
                            let added: f64 = now.iter().map(|x| x.abs()).sum::<f64>()
                                - was.iter().map(|x| x.abs()).sum::<f64>();
                            moves.push((added, v, micro.bias[v], micro.scale[v]));
                        }
                    }
                }
                micro.bias[v] = bias;
                micro.scale[v] = scale;
            }
            moves.sort_by(|a, b| a.0.total_cmp(&b.0));
            // The first whose changed lines all reach the surface again.
            for (_, v, bias, scale) in moves.into_iter().take(WIDEN_TRIES) {
                let ids: Vec<u32> = rings
                    .faces_of(v)
                    .iter()
                    .flat_map(|&g| micro.topology.face_vertices(g as usize).iter().copied())
                    .filter(|&id| {
                        let (c, w) = micro.topology.weights(id);
                        (0..3).any(|k| w[k] != 0.0 && c[k] as usize == v)
                    })
                    .collect();
                let kept = (micro.bias[v], micro.scale[v]);
                let values: Vec<f32> = ids.iter().map(|&id| micro.values[id as usize]).collect();
                micro.bias[v] = bias;
                micro.scale[v] = scale;
                if recast(micro, surface, groups, &ids, &exact) {
                    break;
                }
                (micro.bias[v], micro.scale[v]) = kept;
                for (&id, &t) in ids.iter().zip(&values) {
                    micro.values[id as usize] = t;
                }
            }
        }
        left.retain(|&f| micro.prismoid_volume(f) < 0.0);
        if left.is_empty() {
            break;
        }
        inverted = left;
    }
    Widened { before, after: inverted_faces(micro).len() }
}

/// Quantizes micro-vertices `ids` (their positions `exact`) onto their
/// lines and casts them along the lines onto `surface` as the second cast
/// does; whether every one was hit inside the shell (the values are set
/// either way).
fn recast(
    micro: &mut MicroMesh,
    surface: &Surface,
    groups: &[u32],
    ids: &[u32],
    exact: &[Vec3],
) -> bool {
    let (bottom, thick) = micro.shell_vectors();
    let mut all = true;
    for &id in ids {
        let o = micro.topology.interpolate(id, &bottom);
        let s = micro.topology.interpolate(id, &thick);
        let ss = s.length_squared();
        let t = if ss > 0.0 { ((exact[id as usize] - o).dot(s) / ss).clamp(0.0, 1.0) } else { 0.0 };
        let group = group_of_vertex(&micro.topology, Some(groups), id);
        let hit = cast_on_line(surface, o, s, t, group).filter(|t| (0.0..=1.0).contains(t));
        all &= hit.is_some();
        micro.values[id as usize] = unorm11_step(hit.unwrap_or(t));
    }
    all
}

/// Input vertices farther from the micro-mesh than this many times the
/// 99th percentile of all input vertices' distances are outliers.
const OUTLIER_FACTOR: f32 = 2.0;

/// Micro-vertices moved at most per outlier.
const SNAP_MOVES: usize = 3;

/// A move is kept only if it brings the micro-mesh at least this much
/// closer to the outlier (relative).
const SNAP_GAIN: f32 = 0.9;

/// The staged build's snapping onto the input vertices the micro-mesh
/// misses most, for a micro-mesh made another way (the differentiable
/// construction's result): `input_parts` labels the input's faces and
/// `parts` the base's as [`Staged::input_parts`] and [`Staged::parts`] do
/// (`None`: one part). Returns how many micro-vertices moved.
pub fn snap_outliers_of(
    micro: &mut MicroMesh,
    input: &TriMesh,
    input_parts: Option<&[u32]>,
    parts: Option<&[u32]>,
) -> usize {
    snap_outliers_onto(micro, &InputSurface::new(input, input_parts), parts)
}

/// [`snap_outliers_of`] onto an input whose surface is already built
/// (shared by several micro-meshes of one input).
pub fn snap_outliers_onto(
    micro: &mut MicroMesh,
    input: &InputSurface<'_>,
    parts: Option<&[u32]>,
) -> usize {
    let parts = part_labels(parts, micro.base.face_count());
    snap_outliers(micro, input.mesh, &input.surface, &input.parts, &parts)
}

/// `given` if it labels all `n` faces, else one part.
fn part_labels(given: Option<&[u32]>, n: usize) -> Vec<u32> {
    match given {
        Some(p) if p.len() == n => p.to_vec(),
        _ => vec![0; n],
    }
}

/// The input's surface with its faces' parts, built once for the
/// finishing of several micro-meshes of it ([`rebake_with_detail_from`],
/// [`snap_outliers_onto`]).
pub struct InputSurface<'a> {
    mesh: &'a TriMesh,
    /// Per input face, its part (all 0 without parts).
    parts: Vec<u32>,
    /// Whether parts were given: casts onto the input then stay in their
    /// part.
    grouped: bool,
    surface: Surface,
}

impl<'a> InputSurface<'a> {
    /// The surface of `input`, its faces labelled by `input_parts` (as
    /// [`Staged::input_parts`]; `None`, or not one label per face: one
    /// part).
    #[must_use]
    pub fn new(input: &'a TriMesh, input_parts: Option<&[u32]>) -> Self {
        let grouped = input_parts.is_some_and(|p| p.len() == input.face_count());
        let parts = part_labels(input_parts, input.face_count());
        let surface = Surface::with_groups(input, &parts);
        Self { mesh: input, parts, grouped, surface }
    }
}

/// A [`MicroSurface`]'s BVH, built once for several casts onto it
/// ([`rebake_with_detail_from`]'s start).
pub struct MicroSurfaceBvh(Surface);

impl MicroSurface<'_> {
    /// The BVH of the micro-triangles, grouped by their base face's part.
    #[must_use]
    pub fn bvh(&self) -> MicroSurfaceBvh {
        MicroSurfaceBvh(self.surface())
    }
}

/// Pulls the micro-mesh onto the input vertices it misses most (see the
/// crate docs); each micro-vertex moves at most once, along its shell line,
/// to the UNORM11 step nearest the outlier. Returns how many moved.
fn snap_outliers(
    micro: &mut MicroMesh,
    input: &TriMesh,
    input_surface: &Surface,
    input_parts: &[u32],
    parts: &[u32],
) -> usize {
    let positions = micro.positions();
    let (mesh, surface) =
        MicroSurface { topology: &micro.topology, positions: &positions, parts: Some(parts) }
            .mesh_and_surface();
    let mut vertex_part = vec![u32::MAX; input.vertex_count()];
    for (t, &g) in input.triangles.iter().zip(input_parts) {
        for &v in t {
            vertex_part[v as usize] = g;
        }
    }
    // Every input vertex's distance to the micro-mesh of its part, and the
    // micro-triangle where it is nearest.
    let near: Vec<Option<(f32, u32)>> = input
        .positions
        .par_iter()
        .zip(&vertex_part)
        .map_init(Scratch::default, |scratch, (&p, &g)| {
            let q = surface.closest_point_in(p, scratch, (g != u32::MAX).then_some(g))?;
            Some((q.distance_squared.sqrt(), q.face))
        })
        .collect();
    let mut dist: Vec<f32> = near.iter().flatten().map(|x| x.0).collect();
    if dist.is_empty() {
        return 0;
    }
    let k = (dist.len() - 1) * 99 / 100;
    let limit = OUTLIER_FACTOR * *dist.select_nth_unstable_by(k, f32::total_cmp).1;
    let mut outliers: Vec<(f32, usize, u32)> = near
        .iter()
        .enumerate()
        .filter_map(|(v, x)| x.filter(|x| x.0 > limit).map(|x| (x.0, v, x.1)))
        .collect();
    outliers.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));

    let nv = micro.topology.vertex_count();
    let fans = Lists::from_pairs(
        nv,
        mesh.triangles.iter().enumerate().flat_map(|(ti, t)| t.map(|v| (v, ti as u32))),
    );
    let owners = Lists::from_pairs(
        mesh.triangles.len(),
        near.iter().enumerate().filter_map(|(v, x)| x.map(|x| (x.1, v as u32))),
    );
    let (bottom, thick) = micro.shell_vectors();
    let mut pos = positions;
    let mut moved = vec![false; nv];
    let mut count = 0;
    let mut scratch = Scratch::default();
    // The distance of `p` to the triangles `tris` at positions `pos`.
    let dist_to = |pos: &[Vec3], p: Vec3, tris: &mut dyn Iterator<Item = &u32>| {
        tris.map(|&ti| {
            let [a, b, c] = mesh.triangles[ti as usize].map(|i| pos[i as usize]);
            umesh_query::closest_on_triangle(p, a, b, c).distance(p)
        })
        .fold(f32::INFINITY, f32::min)
    };
    for (_, v, tri) in outliers {
        let q = input.positions[v];
        let g = vertex_part[v];
        // The micro-triangles around the nearest one, and their vertices.
        let mut region: Vec<u32> = mesh.triangles[tri as usize]
            .iter()
            .flat_map(|&id| fans.of(id as usize).iter().copied())
            .collect();
        region.sort_unstable();
        region.dedup();
        let mut candidates: Vec<u32> =
            region.iter().flat_map(|&ti| mesh.triangles[ti as usize]).collect();
        candidates.sort_unstable();
        candidates.dedup();
        let mut current = dist_to(&pos, q, &mut region.iter());
        for _ in 0..SNAP_MOVES {
            let mut best: Option<(f32, u32, f32)> = None;
            for &id in candidates.iter().filter(|&&id| !moved[id as usize]) {
                let o = micro.topology.interpolate(id, &bottom);
                let s = micro.topology.interpolate(id, &thick);
                let ss = s.length_squared();
                if ss <= 0.0 {
                    continue;
                }
                let t = unorm11_step(((q - o).dot(s) / ss).clamp(0.0, 1.0));
                if t == micro.values[id as usize] {
                    continue;
                }
                let old = pos[id as usize];
                pos[id as usize] = o + s * t;
                let around = || region.iter().chain(fans.of(id as usize));
                let to_q = dist_to(&pos, q, &mut around());
                // No other input vertex near the moved micro-vertex may end
                // up beyond the outlier limit (or farther than it was).
                let spoils = to_q < current
                    && fans.of(id as usize).iter().flat_map(|&ti| owners.of(ti as usize)).any(
                        |&w| {
                            let p = input.positions[w as usize];
                            let before = near[w as usize].map_or(0.0, |x| x.0);
                            w as usize != v && dist_to(&pos, p, &mut around()) > before.max(limit)
                        },
                    );
                let x = pos[id as usize];
                pos[id as usize] = old;
                if to_q >= current || spoils {
                    continue;
                }
                let off = input_surface
                    .closest_point_in(x, &mut scratch, (g != u32::MAX).then_some(g))
                    .map_or(f32::INFINITY, |c| c.distance_squared.sqrt());
                let score = to_q.max(off);
                if best.is_none_or(|b| score < b.0) {
                    best = Some((score, id, t));
                }
            }
            match best {
                Some((score, id, t)) if score < SNAP_GAIN * current => {
                    micro.values[id as usize] = t;
                    pos[id as usize] = micro.topology.interpolate(id, &bottom)
                        + micro.topology.interpolate(id, &thick) * t;
                    moved[id as usize] = true;
                    count += 1;
                    current = score;
                }
                _ => break,
            }
        }
    }
    count
}

/// Casts every micro-vertex again, along the line it has in the file's
/// model (`lerp(bottom) + t · lerp(thickness)`, not the baking model's
/// `lerp(p) + s · lerp(n)`, which differs where the bounds vary across a
/// face): from its quantized position, within half the shell either way, on
/// faces that face along the line; its value becomes the hit's, clamped to
/// the shell and quantized. Returns how many micro-vertices were hit.
pub fn rebake_on_shell_lines(micro: &mut MicroMesh, surface: &Surface) -> usize {
    rebake_in(micro, surface, None)
}

/// The group of micro-vertex `id` (its base face's), `None` without groups.
fn group_of_vertex(topology: &MicroTopology, groups: Option<&[u32]>, id: u32) -> Option<u32> {
    let g = groups?;
    let f = topology.origin(id).face;
    g.get(f as usize).copied().filter(|&g| g != u32::MAX)
}

/// [`rebake_on_shell_lines`], each micro-vertex cast only onto the faces of
/// its base face's group.
fn rebake_in(micro: &mut MicroMesh, surface: &Surface, groups: Option<&[u32]>) -> usize {
    recast_each(micro, groups, |o, s, t, group| cast_on_line(surface, o, s, t, group))
}

/// Every micro-vertex of `micro` on its shell line `o + t · s` moved to the
/// line parameter `cast(o, s, t, group)` returns (clamped to the shell,
/// quantized), or left where it is on `None`; returns how many moved.
fn recast_each(
    micro: &mut MicroMesh,
    groups: Option<&[u32]>,
    cast: impl Fn(Vec3, Vec3, f32, Option<u32>) -> Option<f32> + Sync,
) -> usize {
    let (bottom, thick) = micro.shell_vectors();
    let topology = &micro.topology;
    let hits = AtomicU64::new(0);
    micro.values.par_iter_mut().enumerate().for_each(|(id, t)| {
        let id32 = id as u32;
        let o = topology.interpolate(id32, &bottom);
        let s = topology.interpolate(id32, &thick);
        let group = group_of_vertex(topology, groups, id32);
        if let Some(hit) = cast(o, s, *t, group) {
            *t = unorm11_step(hit.clamp(0.0, 1.0));
            hits.fetch_add(1, Ordering::Relaxed);
        }
    });
    hits.load(Ordering::Relaxed) as usize
}

/// The second cast of one micro-vertex on its shell line `o + t · s`: the
/// line parameter (unclamped) of the nearest hit within half the shell
/// either way of `t`, on faces of `group` that face along the line.
fn cast_on_line(surface: &Surface, o: Vec3, s: Vec3, t: f32, group: Option<u32>) -> Option<f32> {
    surface.nearest_along_with(o + s * t, s, 0.5, Facing::Along, group).map(|hit| t + hit.s)
}

/// The UNORM11 step nearest `t` (in [0, 1]).
fn unorm11_step(t: f32) -> f32 {
    let max = f32::from(umesh_core::shell::UNORM11_MAX);
    (t * max).round() / max
}

/// A micro-mesh surface to cast onto: micro-vertex positions over a
/// topology, with the part of every base face (`None`: one part).
#[derive(Clone, Copy, Debug)]
pub struct MicroSurface<'a> {
    /// The topology of the surface.
    pub topology: &'a MicroTopology,
    /// One position per micro-vertex of `topology`.
    pub positions: &'a [Vec3],
    /// The part of every base face (as [`Staged::parts`]).
    pub parts: Option<&'a [u32]>,
}

impl MicroSurface<'_> {
    /// The BVH of the micro-triangles, grouped by their base face's part.
    fn surface(&self) -> Surface {
        self.mesh_and_surface().1
    }

    /// The micro-triangles as a mesh, and [`MicroSurface::surface`] over it.
    fn mesh_and_surface(&self) -> (TriMesh, Surface) {
        let (mut tris, mut faces) = (Vec::new(), Vec::new());
        self.topology.triangles_into(&mut tris, &mut faces);
        let mesh = TriMesh::new(self.positions.to_vec(), tris);
        let surface = match self.parts {
            Some(p) => {
                let groups: Vec<u32> =
                    faces.iter().map(|&f| p.get(f as usize).copied().unwrap_or(u32::MAX)).collect();
                Surface::with_groups(&mesh, &groups)
            }
            None => Surface::new(&mesh),
        };
        (mesh, surface)
    }
}

/// [`rebake_on_shell_lines`] onto `onto`, a micro-mesh surface over the
/// same base (the differentiable method recasts its result onto its own
/// unquantized micro-mesh), each part onto itself. Returns how many
/// micro-vertices were hit.
pub fn rebake_onto(micro: &mut MicroMesh, onto: &MicroSurface<'_>) -> usize {
    rebake_in(micro, &onto.surface(), onto.parts)
}

/// [`rebake_onto`] with the input's detail carried over: each micro-vertex
/// of `micro` is cast along its line of the file's model onto `onto`,
/// onto `from` and onto `input` (each part onto itself, `input_parts`
/// labelling the input's faces as [`Staged::parts`] labels the base's), and
/// lands at `onto`'s hit plus the difference between `input`'s and
/// `from`'s. With `from` a micro-mesh surface on the input (the staged
/// bake's) and `onto` that surface after small moves (the differentiable
/// method's result), this is the moved surface with the input's shape
/// between the micro-vertices restored; `onto` = `from` gives the staged
/// second cast itself. A micro-vertex missing one of the three hits is
/// cast onto `onto` alone. Returns how many carried detail.
pub fn rebake_with_detail(
    micro: &mut MicroMesh,
    onto: &MicroSurface<'_>,
    from: &MicroSurface<'_>,
    input: &TriMesh,
    input_parts: Option<&[u32]>,
) -> usize {
    rebake_with_detail_from(micro, onto, &from.bvh(), &InputSurface::new(input, input_parts))
}

/// [`rebake_with_detail`] with the start's BVH (`from.bvh()`) and the
/// input's surface built beforehand, as several micro-meshes over one
/// start share them.
pub fn rebake_with_detail_from(
    micro: &mut MicroMesh,
    onto: &MicroSurface<'_>,
    from: &MicroSurfaceBvh,
    input: &InputSurface<'_>,
) -> usize {
    let (onto_s, from_s, input_s) = (onto.surface(), &from.0, &input.surface);
    let carried = AtomicU64::new(0);
    recast_each(micro, onto.parts, |o, s, t, group| {
        let moved = cast_on_line(&onto_s, o, s, t, group)?;
        let input_group = group.filter(|_| input.grouped);
        let detail = match (
            cast_on_line(from_s, o, s, t, group),
            cast_on_line(input_s, o, s, t, input_group),
        ) {
            (Some(a), Some(b)) => {
                carried.fetch_add(1, Ordering::Relaxed);
                b - a
            }
            _ => 0.0,
        };
        Some(moved + detail)
    });
    carried.load(Ordering::Relaxed) as usize
}

/// The inverted prismoids of `micro` unfolded by widening bounds, its
/// micro-vertices re-cast onto `onto` (a micro-mesh surface over the same
/// base, as [`rebake_onto`]): what the staged build does after its second
/// cast, for the differentiable method's result.
pub fn widen_inverted_onto(micro: &mut MicroMesh, onto: &MicroSurface<'_>) -> Widened {
    // Most results have no inverted prismoid: no surface to build then.
    if inverted_faces(micro).is_empty() {
        return Widened::default();
    }
    let groups =
        onto.parts.map_or_else(|| vec![u32::MAX; micro.base.face_count()], <[u32]>::to_vec);
    widen_inverted(micro, &onto.surface(), &groups)
}

/// [`bake`] onto `onto`, a micro-mesh surface over the same base, with
/// micro-vertices on the lines `lerp(p) + s · lerp(directions)` of
/// `topology`, each part onto itself: how another micro-mesh's surface is
/// expressed on new lines without moving it.
#[must_use]
pub fn bake_onto(
    base: &TriMesh,
    directions: &[Vec3],
    topology: &MicroTopology,
    onto: &MicroSurface<'_>,
    bound_factor: f32,
) -> Vec<f32> {
    let surface = onto.surface();
    bake_in(base, directions, topology, &surface, onto.parts, bound_factor, &|_, _, _| {}).0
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
    bake_in(base, directions, topology, surface, None, bound_factor, progress)
}

/// [`bake`], each micro-vertex cast only onto the faces of its base face's
/// group (`groups[f]` per base face, for a surface built with groups): a
/// part's micro-mesh lands on that part, not on another part beside or
/// through it (an eyeball in its socket, a belt on a body).
fn bake_in(
    base: &TriMesh,
    directions: &[Vec3],
    topology: &MicroTopology,
    surface: &Surface,
    groups: Option<&[u32]>,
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
    progress("bake", 0, n as u64);
    d.par_chunks_mut(chunk).enumerate().for_each_init(Scratch::default, |scratch, (c, out)| {
        for (j, slot) in out.iter_mut().enumerate() {
            let id = (c * chunk + j) as u32;
            let p = topology.interpolate(id, &base.positions);
            let dir = topology.interpolate(id, directions);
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
            // Only the side of the surface that faces along the direction:
            // on thin parts (fingers, ears, claws) the nearest hit is often
            // the back of the part, which folds the micro-mesh through it.
            let group = group_of_vertex(topology, groups, id);
            let hit = surface.nearest_along_with(p, dir, bound, Facing::Along, group);
            *slot = match hit {
                Some(hit) => hit.s,
                None => {
                    fallbacks.fetch_add(1, Ordering::Relaxed);
                    match surface.closest_point_in(p, scratch, group) {
                        // Projected onto the line and kept within the same
                        // bound: where interpolated directions nearly cancel
                        // the projection would otherwise explode the shell.
                        // (`max`/`min`, not `clamp`: no panic on a NaN bound.)
                        Some(q) if dl > 1e-6 && bound > 0.0 => {
                            ((q.point - p).dot(dir) / (dl * dl)).max(-bound).min(bound)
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
    use umesh_core::{sample, validate, vertex_normals};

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
        let mut scratch = Scratch::default();
        let worst = tess
            .positions
            .iter()
            .map(|p| surface.closest_point(*p, &mut scratch).unwrap().distance_squared.sqrt())
            .fold(0.0, f32::max);
        let diag = input.bounding_box().unwrap().diagonal() as f32;
        assert!(worst < 0.01 * diag, "worst distance {worst}");
        assert!(out.fallbacks < tess.vertex_count() / 20, "{} fallbacks", out.fallbacks);
    }

    /// A shell whose bounds vary across faces: after the second cast every
    /// micro-vertex of a sphere lies on it within a quantization step,
    /// where the first cast, quantized onto the file's lines, did not.
    #[test]
    fn the_second_cast_puts_micro_vertices_back_on_the_surface() {
        let input = sample::noisy_sphere(32, 5);
        let params = StagedParams { ratio: 32.0, level: 3, ..Default::default() };
        let out = build_staged(&input, &params, &|_, _, _| {}).unwrap();
        let surface = Surface::new(&input);
        let worst = |m: &MicroMesh| {
            let mut scratch = Scratch::default();
            m.positions()
                .iter()
                .map(|p| surface.closest_point(*p, &mut scratch).unwrap().distance_squared.sqrt())
                .fold(0.0f32, f32::max)
        };
        // The first cast alone, quantized onto the file's lines.
        let m = &out.micro;
        let (d, _) =
            bake(&m.base, &m.directions, &m.topology, &surface, params.bound_factor, &|_, _, _| {});
        let first = MicroMesh::fit(m.base.clone(), m.directions.clone(), m.topology.clone(), &d);
        let step = m.scale.iter().fold(0.0f32, |a, s| a.max(*s)) / 2047.0;
        let (after, before) = (worst(m), worst(&first));
        assert!(after < before / 2.0, "{after} vs {before}");
        assert!(after < step, "{after} (step {step})");
    }

    /// The connected component (through shared vertices) of every face.
    fn face_components(mesh: &TriMesh) -> Vec<u32> {
        let mut sets = umesh_core::DisjointSets::new(mesh.vertex_count());
        for t in &mesh.triangles {
            sets.union(t[0], t[1]);
            sets.union(t[1], t[2]);
        }
        mesh.triangles.iter().map(|t| sets.find(t[0])).collect()
    }
    /// Two nested spheres 0.5 % apart, as separate components: each part's
    /// micro-mesh lands on its own sphere, where the nearest facing hit of
    /// the outer part's chords is often the inner sphere.
    #[test]
    fn each_component_bakes_onto_itself() {
        let mut mesh = sample::icosphere(32);
        let n = mesh.vertex_count() as u32;
        let inner = sample::icosphere(32);
        mesh.positions.extend(inner.positions.iter().map(|p| *p * 0.995));
        mesh.triangles.extend(inner.triangles.iter().map(|t| t.map(|i| i + n)));
        let params = StagedParams { ratio: 64.0, level: 3, ..Default::default() };
        let out = build_staged(&mesh, &params, &|_, _, _| {}).unwrap();
        let m = &out.micro;
        let groups = face_components(&m.base);
        let x = m.positions();
        let group = |id: u32| groups[m.topology.origin(id).face as usize];
        let ids = 0..m.topology.vertex_count() as u32;
        // Each base component's micro-vertices: all on one sphere, and the
        // two components on different spheres.
        let mut target = std::collections::HashMap::new();
        for id in ids.clone() {
            let r = x[id as usize].length();
            let want = if (r - 1.0).abs() < (r - 0.995).abs() { 1.0f32 } else { 0.995 };
            let t = *target.entry(group(id)).or_insert(want);
            assert!((r - t).abs() < 1e-3, "micro-vertex {id}: radius {r}, its part's is {t}");
        }
        assert_eq!(target.len(), 2);
        assert_ne!(target.values().next(), target.values().nth(1));
    }

    /// A sphere with a sharp ridge around its equator, narrower than the
    /// micro-vertex spacing: the cast micro-vertices step over its crest.
    fn ridged_sphere() -> TriMesh {
        let mut mesh = sample::icosphere(48);
        for p in &mut mesh.positions {
            let ridge = (1.0 - p.y.abs() / 0.03).max(0.0);
            *p *= 1.0 + 0.06 * ridge;
        }
        mesh
    }

    /// The largest distance of `input`'s vertices to `micro`, and of
    /// `micro`'s micro-vertices to `input`.
    fn distances(input: &TriMesh, micro: &MicroMesh) -> (f32, f32) {
        let tess = micro.tessellate();
        let mut scratch = Scratch::default();
        let far = |from: &TriMesh, to: &TriMesh, scratch: &mut Scratch| {
            let surface = Surface::new(to);
            from.positions
                .iter()
                .map(|p| surface.closest_point(*p, scratch).unwrap().distance_squared.sqrt())
                .fold(0.0f32, f32::max)
        };
        (far(input, &tess, &mut scratch), far(&tess, input, &mut scratch))
    }

    #[test]
    fn snapping_pulls_the_micro_mesh_onto_a_sharp_ridge() {
        let input = ridged_sphere();
        let params = StagedParams { ratio: 64.0, level: 2, ..Default::default() };
        let snapped = build_staged(&input, &params, &|_, _, _| {}).unwrap();
        let plain =
            build_staged(&input, &StagedParams { snap_outliers: false, ..params }, &|_, _, _| {})
                .unwrap();
        assert_eq!(plain.snapped, 0);
        assert!(snapped.snapped > 0);
        let (miss_snapped, off_snapped) = distances(&input, &snapped.micro);
        let (miss_plain, off_plain) = distances(&input, &plain.micro);
        // The input vertices the micro-mesh missed most come closer, and no
        // micro-vertex is moved farther from the input than they were.
        assert!(miss_snapped < 0.8 * miss_plain, "{miss_snapped} vs {miss_plain}");
        assert!(off_snapped <= off_plain.max(miss_plain), "{off_snapped} vs {off_plain}");
        // Only values change, and only of the micro-vertices counted.
        assert_eq!(snapped.micro.base, plain.micro.base);
        let changed =
            snapped.micro.values.iter().zip(&plain.micro.values).filter(|(a, b)| a != b).count();
        assert_eq!(changed, snapped.snapped);
    }

    #[test]
    fn widening_repairs_inverted_prismoids_and_keeps_the_micro_mesh() {
        let base = sample::icosphere(3);
        let mut dirs = vertex_normals(&base);
        // The corners of face 0 lean far over its centre: with a shell two
        // edges thick, its top folds over its bottom.
        let t = base.triangles[0];
        let c = t.iter().map(|&v| base.positions[v as usize]).sum::<Vec3>() / 3.0;
        for &v in &t {
            let p = base.positions[v as usize];
            dirs[v as usize] = (dirs[v as usize] + (c - p).normalize() * 4.0).normalize();
        }
        let edge = base.positions[t[0] as usize].distance(base.positions[t[1] as usize]);
        let topology = MicroTopology::uniform(&base, 2).unwrap();
        let mut rng = umesh_core::SplitMix64::new(5);
        let d: Vec<f32> = (0..topology.vertex_count())
            .map(|_| 2.0 * edge * (rng.below(1000) as f32 / 1000.0))
            .collect();
        let mut micro = MicroMesh::fit(base, dirs, topology, &d);
        let before = inverted(&micro);
        assert!(before > 0);
        let surface = Surface::new(&micro.tessellate());
        let x = micro.positions();
        let groups = vec![0; micro.base.face_count()];
        let w = widen_inverted(&mut micro, &surface, &groups);
        assert_eq!(w, Widened { before, after: inverted(&micro) });
        assert!(w.after < w.before, "{w:?}");
        // The micro-vertices on a changed line were cast onto the surface
        // again: all still on it within a quantization step of the widest
        // shell; the others did not move at all.
        let step = micro.scale.iter().zip(&micro.directions).map(|(s, n)| s * n.length());
        let step = step.fold(0.0f32, f32::max) / 2047.0;
        let mut scratch = Scratch::default();
        let mut moved = 0;
        for (a, b) in x.iter().zip(&micro.positions()) {
            let off = surface.closest_point(*b, &mut scratch).unwrap().distance_squared.sqrt();
            assert!(off < step, "{b} is {off} off the surface (step {step})");
            moved += usize::from(a != b);
        }
        assert!(moved > 0 && moved < x.len() / 4, "{moved} of {} moved", x.len());
    }

    fn inverted(m: &MicroMesh) -> usize {
        m.prismoid_volumes().iter().filter(|&&v| v < 0.0).count()
    }

    #[test]
    fn bad_parameters_are_refused_before_any_work() {
        let input = sample::noisy_sphere(8, 1);
        let run = |p: StagedParams| build_staged(&input, &p, &|_, _, _| {}).err();
        let d = StagedParams::default;
        assert_eq!(
            run(StagedParams { bound_factor: -1.0, ..d() }),
            Some(BakeError::Bound { bound: -1.0 })
        );
        assert!(matches!(
            run(StagedParams { bound_factor: f32::NAN, ..d() }),
            Some(BakeError::Bound { .. })
        ));
        assert_eq!(run(StagedParams { level: 9, ..d() }), Some(BakeError::Level { level: 9 }));
        assert!(matches!(
            run(StagedParams { ratio: f32::INFINITY, ..d() }),
            Some(BakeError::Ratio { .. })
        ));
        assert!(matches!(
            run(StagedParams { levels: Some(vec![1; 3]), ratio: 16.0, ..d() }),
            Some(BakeError::LevelCount { given: 3, .. })
        ));
    }

    #[test]
    fn a_single_triangle_bakes_to_itself() {
        let tri = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let out = build_staged(&tri, &StagedParams::default(), &|_, _, _| {}).unwrap();
        assert_eq!(out.decimation.faces, 1);
        for p in out.micro.positions() {
            assert!(p.z.abs() < 1e-4, "{p}");
        }
    }
}
