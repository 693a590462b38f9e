//! The base mesh: QEM decimation with meshoptimizer (Garland & Heckbert
//! 1997; Kapoulkine's meshoptimizer simplifier) to 1/ratio of the faces,
//! with its `RegularizeLight` option (more even triangles, which suits
//! micro-mesh base meshes), the input's boundaries locked or free to move
//! along themselves ([`Boundaries`]), then checked and, where meshopt left
//! them, non-manifold edges and vertices repaired. Restored and mended
//! components (below) are paid for from the global target by a secant
//! iteration, so that the base lands within 2 % of the budget.
//!
//! Kept vertices move to the position that minimizes their quadric
//! (meshopt's `simplifyWithUpdate`), not stay on an input vertex: a base
//! mesh off the surface, between its bumps, is what displacement along
//! normals reconstructs best (measured in BENCHMARKS.md: +0.4 to +1.0 dB of
//! PSNR on the dev meshes against vertices kept in place).
//!
//! Every connected component of the input keeps faces: meshopt decimates
//! globally and may collapse a small component to nothing (ten tiny
//! spheres beside a large one, or a huge ratio); such a component is
//! decimated again on its own to its share of the budget, or kept whole
//! when it is too small for that, unless the caller allows dropping it.
//! A component that global decimation leaves non-manifold (the two sides
//! of a thin part collapsed onto each other) with fewer faces than its
//! share is decimated again on its own with more faces, up to its share,
//! until it is manifold: repair would otherwise cut its faces away and
//! leave holes (the ogre's loincloth: +0.7 dB, BENCHMARKS.md). The faces
//! restored and mended components take come out of the global budget.

use crate::BakeError;
use glam::Vec3;
use umesh_core::{CleanupParams, DisjointSets, TriMesh, cleanup, make_manifold, validate};

/// Options of [`decimate`].
#[derive(Clone, Debug, PartialEq)]
pub struct DecimateParams {
    /// Input faces per base face (≥ 1).
    pub ratio: f32,
    /// Let components that decimation collapses disappear instead of
    /// restoring them.
    pub allow_dropped_components: bool,
    /// Whether boundary vertices are locked or free to move along their
    /// boundary first.
    pub boundaries: Boundaries,
    /// How strongly meshopt evens out the base's triangles.
    pub regularization: Regularization,
}

impl Default for DecimateParams {
    fn default() -> Self {
        Self {
            ratio: 64.0,
            allow_dropped_components: false,
            boundaries: Boundaries::default(),
            regularization: Regularization::default(),
        }
    }
}

/// How strongly decimation evens out the base's triangles (meshopt's
/// regularization options). Neither is better on every mesh
/// (BENCHMARKS.md): umesh-opt's pipeline can bake both and compare
/// renders.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Regularization {
    /// meshopt's `RegularizeLight`: more even triangles at little cost in
    /// geometry.
    #[default]
    Light,
    /// meshopt's `Regularize`: still more even triangles, for more
    /// geometric error.
    Full,
}

/// How decimation treats the input's boundaries (holes and open borders).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Boundaries {
    /// Locked (an open scan keeps its outline exactly); freed only where
    /// the locked boundary vertices keep the base more than 3 % above the
    /// budget.
    #[default]
    LockedFirst,
    /// Free to move along their boundary (meshopt collapses along them and
    /// closes the smallest holes); locked only where that misses the
    /// budget.
    FreeFirst,
}

/// What decimation achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct DecimateReport {
    /// Faces asked for.
    pub target_faces: usize,
    /// Faces of the base mesh.
    pub faces: usize,
    /// Vertices of the base mesh.
    pub vertices: usize,
    /// meshopt's error, relative to the mesh extent.
    pub relative_error: f32,
    /// Faces dropped to repair non-manifold edges.
    pub non_manifold_faces_dropped: usize,
    /// Vertex copies added to repair non-manifold vertices.
    pub vertices_split: usize,
    /// Connected components of the input.
    pub components: usize,
    /// Components that global decimation collapsed and that were decimated
    /// again on their own (or kept whole).
    pub components_restored: usize,
    /// Components that have no face in the base mesh (only when dropping is
    /// allowed).
    pub components_dropped: usize,
    /// Components decimated again on their own, with more faces, because
    /// global decimation left them non-manifold.
    pub components_mended: usize,
    /// Whether boundaries had to be freed to meet the budget (locked, the
    /// base stayed more than 3 % above it): boundary vertices then moved
    /// along their boundary and the smallest holes closed.
    pub boundaries_freed: bool,
    /// Boundary loops (holes and open borders) of the input.
    pub input_boundary_loops: usize,
    /// Boundary loops of the base mesh.
    pub boundary_loops: usize,
}

/// One decimation result, before manifold repair.
struct Candidate {
    base: TriMesh,
    /// The input component of every base vertex position.
    part_at: std::collections::HashMap<[u32; 3], u32>,
    error: f32,
    restored: usize,
    dropped: usize,
    /// Faces more than 3 % above the target.
    over: bool,
    /// The target.
    target: usize,
    non_manifold: usize,
    /// Made with boundaries free to move.
    freed: bool,
    mended: usize,
}

impl Candidate {
    /// Within the budget first (or, above it, fewer faces; below it, more),
    /// then fewer non-manifold edges.
    fn better_than(&self, other: &Self) -> bool {
        let key = |c: &Self| {
            let n = c.base.face_count();
            let under = (c.target * 97 / 100).saturating_sub(n);
            (c.over, if c.over { n } else { 0 }, under, c.non_manifold)
        };
        key(self) < key(other)
    }
}

/// The ratio between successive face counts [`Components::mend`] tries.
const MEND_STEP: f64 = 1.15;

/// Rounds of decimation that bring the base, restored and mended
/// components included, to its target (within 2 %, or 3 % where nothing
/// was restored or mended).
const BUDGET_ROUNDS: usize = 5;

/// Smallest face count a component keeps (a tetrahedron), or all its faces
/// when it has fewer.
const MIN_COMPONENT_FACES: usize = 4;

/// Decimates `mesh` (welded and cleaned) to about `faces / ratio` faces.
///
/// # Errors
/// When `ratio` is not ≥ 1, the mesh has no face, or no manifold base mesh
/// results.
pub fn decimate(
    mesh: &TriMesh,
    params: &DecimateParams,
) -> Result<(TriMesh, DecimateReport), BakeError> {
    decimate_parts(mesh, params).map(|(base, _, report)| (base, report))
}

/// Which connected component ("part") of the input every face of the input
/// and of the base mesh belongs to; the labels are the same on both sides.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Parts {
    /// The part of every input face.
    pub input: Vec<u32>,
    /// The part of every base face.
    pub base: Vec<u32>,
}

/// [`decimate`], also returning the [`Parts`] (decimation keeps the
/// input's components apart, so every base face stands for one).
///
/// # Errors
/// As [`decimate`].
pub fn decimate_parts(
    mesh: &TriMesh,
    params: &DecimateParams,
) -> Result<(TriMesh, Parts, DecimateReport), BakeError> {
    let ratio = params.ratio;
    if !(ratio >= 1.0 && ratio.is_finite()) {
        return Err(BakeError::Ratio { ratio });
    }
    if mesh.face_count() == 0 {
        return Err(BakeError::EmptyBase);
    }
    let faces = mesh.face_count();
    let target_faces =
        ((faces as f64 / f64::from(ratio)).round() as usize).max(MIN_COMPONENT_FACES).min(faces);
    let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
    let components = Components::new(mesh);
    use meshopt::SimplifyOptions as O;
    // meshopt can leave a few non-manifold edges (3 at 1M → 15.7k faces,
    // measured); a slightly different target count or regularization
    // usually avoids them, and that is better than cutting holes to repair.
    // `RegularizeLight` by default; `Regularize` trades more geometry for
    // even triangles, which renders better on some meshes (igea +0.7 dB)
    // and worse on most (BENCHMARKS.md, session 19).
    //
    // `LockedFirst`: boundaries are locked first (an open scan keeps its
    // outline exactly); where the locked boundary vertices keep the base
    // above the budget (a range scan with hundreds of small holes stops at
    // several times the target), the boundaries are freed: meshopt then
    // collapses along them and closes the smallest holes, and the budget is
    // met. `FreeFirst` the other way round. Neither is better on every open
    // mesh (BENCHMARKS.md); umesh-opt's pipeline bakes both and compares
    // renders.
    let allow = params.allow_dropped_components;
    let mut best: Option<Candidate> = None;
    let locks = match params.boundaries {
        Boundaries::LockedFirst => [O::LockBorder, O::None],
        Boundaries::FreeFirst => [O::None, O::LockBorder],
    };
    let regularize = match params.regularization {
        Regularization::Light => O::RegularizeLight,
        Regularization::Full => O::Regularize,
    };
    for lock in locks {
        let attempts = [
            (regularize | lock, 1.0f32),
            (regularize | lock, 1.03),
            (regularize | lock, 0.97),
            (lock, 1.0),
        ];
        for (options, factor) in attempts {
            let target = ((target_faces as f32 * factor) as usize).clamp(1, faces);
            // Restored and mended components cost faces: take them from the
            // global budget (a fixed-point iteration on the global target)
            // so that the base still lands near the target.
            let mut global = target;
            let mut last: Option<(usize, usize)> = None;
            let mut round = 0;
            let (s, restored, dropped, mended) = loop {
                let mut s = simplify(&positions, &indices, global, options)?;
                let (restored, dropped, restored_faces) =
                    components.restore(&positions, &mut s, ratio, options, allow)?;
                let (mended, mended_faces) = components.mend(&positions, &mut s, ratio, options)?;
                // What cleanup will keep: holes that freed boundaries close
                // leave degenerate and duplicate faces behind.
                let got = kept_faces(&s.positions, &s.indices).count();
                round += 1;
                let band = if restored_faces + mended_faces > 0 { 2 } else { 3 };
                if round == BUDGET_ROUNDS || got.abs_diff(target) * 100 <= target * band {
                    break (s, restored, dropped, mended);
                }
                // A secant step: restored and mended faces do not grow
                // one for one with the global target.
                let slope = match last {
                    Some((g, n)) if g != global => {
                        ((got as f64 - n as f64) / (global as f64 - g as f64)).clamp(0.3, 2.0)
                    }
                    _ => 1.0,
                };
                last = Some((global, got));
                let step = (target as f64 - got as f64) / slope;
                global = ((global as f64 + step).round().max(1.0) as usize).min(faces);
            };
            let error = s.error;
            // The input component of every kept vertex, by position: cleanup
            // renumbers vertices but copies positions bit for bit.
            let part_at: std::collections::HashMap<[u32; 3], u32> = s
                .indices
                .iter()
                .map(|&v| {
                    (s.positions[v as usize].map(f32::to_bits), components.of_vertex[v as usize])
                })
                .collect();
            let mut base = TriMesh::new(
                s.positions.into_iter().map(Vec3::from).collect(),
                s.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
            );
            cleanup(&mut base, &CleanupParams::default());
            let c = Candidate {
                over: base.face_count() * 100 > target_faces * 103,
                target: target_faces,
                non_manifold: validate(&base).non_manifold_edges.len(),
                base,
                part_at,
                error,
                restored,
                dropped,
                freed: lock == O::None,
                mended,
            };
            let done = c.non_manifold == 0;
            if best.as_ref().is_none_or(|b| c.better_than(b)) {
                best = Some(c);
            }
            if done {
                break;
            }
        }
        if best.as_ref().is_some_and(|b| !b.over) {
            break;
        }
    }
    let Candidate { mut base, part_at, error, restored, dropped, freed, mended, .. } =
        best.ok_or(BakeError::EmptyBase)?;
    let (non_manifold_faces_dropped, vertices_split) = make_manifold(&mut base);
    // No welding now: it would merge the copies of split vertices again.
    cleanup(&mut base, &CleanupParams { weld: false, ..CleanupParams::default() });
    if base.face_count() == 0 {
        return Err(BakeError::EmptyBase);
    }
    let report = validate(&base);
    if !report.is_manifold() {
        return Err(BakeError::NonManifoldBase {
            edges: report.non_manifold_edges.len(),
            vertices: report.non_manifold_vertices.len(),
        });
    }
    let r = DecimateReport {
        target_faces,
        faces: base.face_count(),
        vertices: base.vertex_count(),
        relative_error: error,
        non_manifold_faces_dropped,
        vertices_split,
        components: components.count,
        components_restored: restored,
        components_dropped: dropped,
        components_mended: mended,
        boundaries_freed: freed,
        input_boundary_loops: validate(mesh).boundary_loops,
        boundary_loops: report.boundary_loops,
    };
    let parts = Parts {
        input: mesh
            .triangles
            .iter()
            .map(|t| components.of_vertex.get(t[0] as usize).copied().unwrap_or(u32::MAX))
            .collect(),
        base: base
            .triangles
            .iter()
            .map(|t| {
                let at = base.positions[t[0] as usize].to_array().map(f32::to_bits);
                part_at.get(&at).copied().unwrap_or(u32::MAX)
            })
            .collect(),
    };
    Ok((base, parts, r))
}

/// What [`simplify`] returns.
struct Simplified {
    /// The kept triangles, flattened.
    indices: Vec<u32>,
    /// meshopt's error, relative to the mesh extent.
    error: f32,
    /// Every vertex's position, moved or not.
    positions: Vec<[f32; 3]>,
}

/// meshopt's simplification of the triangles `indices` over `positions`
/// to at most `target` faces, moving kept vertices to their quadrics'
/// minima. The input unchanged when it already has no more faces.
fn simplify(
    positions: &[[f32; 3]],
    indices: &[u32],
    target: usize,
    options: meshopt::SimplifyOptions,
) -> Result<Simplified, BakeError> {
    let mut moved = positions.to_vec();
    // meshopt asserts `target_index_count <= index_count` (an abort, not a
    // panic): never ask it for more than there is.
    if 3 * target >= indices.len() {
        return Ok(Simplified { indices: indices.to_vec(), error: 0.0, positions: moved });
    }
    if let Some(&i) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        return Err(BakeError::VertexData { reason: format!("index {i} out of range") });
    }
    let mut out = indices.to_vec();
    let mut error = 0.0f32;
    let n = meshopt::simplify_with_update(
        &mut out,
        &mut moved,
        &mut [],
        &[],
        0,
        None,
        3 * target,
        1.0,
        options,
        Some(&mut error),
    );
    out.truncate(n);
    Ok(Simplified { indices: out, error, positions: moved })
}

/// The connected components of the input (through shared vertices).
struct Components {
    /// Component of every vertex (`u32::MAX` for unreferenced ones).
    of_vertex: Vec<u32>,
    /// Face indices of every component, flattened.
    indices: Vec<Vec<u32>>,
    /// The vertices of every component, ascending.
    vertices: Vec<Vec<u32>>,
    count: usize,
}

impl Components {
    fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertex_count();
        let mut sets = DisjointSets::new(n);
        for t in &mesh.triangles {
            sets.union(t[0], t[1]);
            sets.union(t[1], t[2]);
        }
        let mut id_of_root = vec![u32::MAX; n];
        let mut of_vertex = vec![u32::MAX; n];
        let mut indices: Vec<Vec<u32>> = Vec::new();
        for t in &mesh.triangles {
            let root = sets.find(t[0]) as usize;
            if id_of_root[root] == u32::MAX {
                id_of_root[root] = indices.len() as u32;
                indices.push(Vec::new());
            }
            let c = id_of_root[root];
            for &v in t {
                of_vertex[v as usize] = c;
            }
            indices[c as usize].extend_from_slice(t);
        }
        let count = indices.len();
        let mut vertices = vec![Vec::new(); count];
        for (v, &c) in of_vertex.iter().enumerate() {
            if c != u32::MAX {
                vertices[c as usize].push(v as u32);
            }
        }
        Self { of_vertex, indices, vertices, count }
    }

    /// Gives every component that has fewer than its minimum of faces in
    /// `out` (raw decimation output) its own decimation, appended to
    /// `out.indices`, its vertices' positions written into `out.positions`;
    /// returns the (restored, dropped) counts and the faces this added. With
    /// `allow_drop`, nothing is restored and the collapsed components are
    /// counted as dropped.
    fn restore(
        &self,
        positions: &[[f32; 3]],
        out: &mut Simplified,
        ratio: f32,
        options: meshopt::SimplifyOptions,
        allow_drop: bool,
    ) -> Result<(usize, usize, usize), BakeError> {
        // Count what cleanup will keep: distinct, non-degenerate faces.
        let mut kept = vec![0usize; self.count];
        let mut seen = std::collections::HashSet::new();
        for t in out.indices.chunks_exact(3) {
            let c = self.of_vertex[t[0] as usize];
            if c != u32::MAX && proper(&out.positions, t) && seen.insert(sorted(t)) {
                kept[c as usize] += 1;
            }
        }
        let (mut restored, mut dropped) = (0, 0);
        let before = out.indices.len() / 3;
        for (c, &k) in kept.iter().enumerate() {
            let faces = self.indices[c].len() / 3;
            let floor = faces.min(MIN_COMPONENT_FACES);
            if k >= floor {
                continue;
            }
            if allow_drop {
                dropped += usize::from(k == 0);
                continue;
            }
            // Drop what is left of it, then decimate it alone, over its own
            // vertices (renumbered: the cost stays that of the component).
            retain_triangles(&mut out.indices, |t| self.of_vertex[t[0] as usize] != c as u32);
            let target = ((faces as f64 / f64::from(ratio)).round() as usize).max(floor);
            let vertices = &self.vertices[c];
            let local = |v: u32| vertices.binary_search(&v).map_or(u32::MAX, |i| i as u32);
            let own: Vec<[f32; 3]> = vertices.iter().map(|&v| positions[v as usize]).collect();
            let own_indices: Vec<u32> = self.indices[c].iter().map(|&v| local(v)).collect();
            let mine = simplify(&own, &own_indices, target, options)?;
            let mut mine_seen = std::collections::HashSet::new();
            let distinct = mine
                .indices
                .chunks_exact(3)
                .filter(|t| proper(&mine.positions, t) && mine_seen.insert(sorted(t)))
                .count();
            if distinct >= floor {
                out.indices.extend(mine.indices.iter().map(|&i| vertices[i as usize]));
                for (&v, p) in vertices.iter().zip(&mine.positions) {
                    out.positions[v as usize] = *p;
                }
            } else {
                out.indices.extend_from_slice(&self.indices[c]);
                for &v in vertices {
                    out.positions[v as usize] = positions[v as usize];
                }
            }
            restored += 1;
        }
        Ok((restored, dropped, (out.indices.len() / 3).saturating_sub(before)))
    }
}

impl Components {
    /// Decimates again, on its own, every component that `out` leaves with
    /// non-manifold edges (a thin part's two sides, a cloth's, collapse onto
    /// each other) and fewer faces than its share of the budget (its input
    /// faces / `ratio`) by more than a step, keeping the first manifold result of the face
    /// counts `k`, `1.15 k`, `1.15² k`, … (`k` its faces in `out`) up to
    /// its share: the alternative is to cut faces away, which leaves holes
    /// in the micro-mesh (the ogre's loincloth, 17,152 faces that global
    /// decimation gives 68, is manifold at 246; its share is 268). Returns
    /// the components mended and the faces added.
    fn mend(
        &self,
        positions: &[[f32; 3]],
        out: &mut Simplified,
        ratio: f32,
        options: meshopt::SimplifyOptions,
    ) -> Result<(usize, usize), BakeError> {
        let (mut mended, mut added) = (0, 0);
        let bad = non_manifold_labels(&out.positions, &out.indices, |v| self.of_vertex[v as usize]);
        for c in bad {
            let kept = out
                .indices
                .chunks_exact(3)
                .filter(|t| self.of_vertex[t[0] as usize] == c && proper(&out.positions, t))
                .count();
            let vertices = &self.vertices[c as usize];
            let local = |v: u32| vertices.binary_search(&v).map_or(u32::MAX, |i| i as u32);
            let own: Vec<[f32; 3]> = vertices.iter().map(|&v| positions[v as usize]).collect();
            let own_indices: Vec<u32> =
                self.indices[c as usize].iter().map(|&v| local(v)).collect();
            let share = (own_indices.len() / 3) as f64 / f64::from(ratio);
            let k = kept as f64;
            if k * MEND_STEP > share {
                // Not short of faces (a mesh of one part never is): more
                // would come out of the others'.
                continue;
            }
            let most = share;
            let mut targets: Vec<usize> = std::iter::successors(Some(k), |t| Some(t * MEND_STEP))
                .take_while(|&t| t <= most)
                .chain([most])
                .map(|t| (t.ceil() as usize).max(MIN_COMPONENT_FACES))
                .collect();
            targets.sort_unstable();
            targets.dedup();
            for target in targets {
                let mine = simplify(&own, &own_indices, target, options)?;
                if !non_manifold_labels(&mine.positions, &mine.indices, |_| 0).is_empty() {
                    continue;
                }
                retain_triangles(&mut out.indices, |t| self.of_vertex[t[0] as usize] != c);
                added += (mine.indices.len() / 3).saturating_sub(kept);
                out.indices.extend(mine.indices.iter().map(|&i| vertices[i as usize]));
                for (&v, p) in vertices.iter().zip(&mine.positions) {
                    out.positions[v as usize] = *p;
                }
                mended += 1;
                break;
            }
        }
        Ok((mended, added))
    }
}

/// The labels (`label` of a face's first corner; `u32::MAX` for none) of
/// the faces on a non-manifold edge (more than two faces, vertices told
/// apart by position, as cleanup will weld them) among the proper,
/// distinct triangles `indices` over `positions`, ascending.
fn non_manifold_labels(
    positions: &[[f32; 3]],
    indices: &[u32],
    label: impl Fn(u32) -> u32,
) -> Vec<u32> {
    let mut edges: std::collections::HashMap<([u32; 3], [u32; 3]), (u32, u32)> =
        std::collections::HashMap::new();
    for (t, k) in kept_faces(positions, indices) {
        let c = label(t[0]);
        for (a, b) in [(k[0], k[1]), (k[1], k[2]), (k[0], k[2])] {
            edges.entry((a, b)).or_insert((0, c)).0 += 1;
        }
    }
    let mut bad: Vec<u32> =
        edges.values().filter(|&&(n, c)| n > 2 && c != u32::MAX).map(|&(_, c)| c).collect();
    bad.sort_unstable();
    bad.dedup();
    bad
}

/// The proper triangles of `indices` over `positions` that are distinct
/// with vertices told apart by position (what cleanup keeps), each with
/// its corners' position keys in ascending order.
fn kept_faces<'a>(
    positions: &'a [[f32; 3]],
    indices: &'a [u32],
) -> impl Iterator<Item = (&'a [u32], [[u32; 3]; 3])> + 'a {
    let key = |v: u32| positions[v as usize].map(f32::to_bits);
    let mut seen = std::collections::HashSet::new();
    indices.chunks_exact(3).filter_map(move |t| {
        let mut k = [key(t[0]), key(t[1]), key(t[2])];
        k.sort_unstable();
        (proper(positions, t) && seen.insert(k)).then_some((t, k))
    })
}

/// Whether triangle `t` has three distinct corners and a non-zero area.
fn proper(positions: &[[f32; 3]], t: &[u32]) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return false;
    }
    let [a, b, c] = [t[0], t[1], t[2]].map(|i| Vec3::from(positions[i as usize]).as_dvec3());
    (b - a).cross(c - a) != umesh_core::DVec3::ZERO
}

/// The corners of a triangle in ascending order (duplicates of any
/// orientation compare equal).
fn sorted(t: &[u32]) -> [u32; 3] {
    let mut k = [t[0], t[1], t[2]];
    k.sort_unstable();
    k
}

/// `retain` over the triangles of a flat index list.
fn retain_triangles(indices: &mut Vec<u32>, mut keep: impl FnMut(&[u32]) -> bool) {
    let mut w = 0;
    for r in (0..indices.len() / 3).map(|t| 3 * t) {
        if keep(&indices[r..r + 3]) {
            indices.copy_within(r..r + 3, w);
            w += 3;
        }
    }
    indices.truncate(w);
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{Vec3, sample, zoo};

    fn ratio(r: f32) -> DecimateParams {
        DecimateParams { ratio: r, ..Default::default() }
    }

    #[test]
    fn full_regularization_gives_more_even_triangles() {
        // Mean shape quality 4√3·area / Σ edge² (1 for an equilateral
        // triangle).
        let quality = |m: &TriMesh| {
            let q: f32 = m
                .triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| m.positions[i as usize]);
                    let area = 0.5 * (b - a).cross(c - a).length();
                    let l2 = (b - a).length_squared()
                        + (c - b).length_squared()
                        + (a - c).length_squared();
                    4.0 * 3f32.sqrt() * area / l2
                })
                .sum();
            q / m.face_count() as f32
        };
        let mesh = sample::noisy_sphere(32, 5);
        let (light, _) = decimate(&mesh, &ratio(24.0)).unwrap();
        let full = DecimateParams { regularization: Regularization::Full, ..ratio(24.0) };
        let (full, r) = decimate(&mesh, &full).unwrap();
        let v = validate(&full);
        assert!(v.is_watertight() && v.is_manifold(), "{v:?}");
        assert!(full.face_count().abs_diff(r.target_faces) * 100 <= 3 * r.target_faces, "{r:?}");
        let (ql, qf) = (quality(&light), quality(&full));
        assert!(qf > ql, "light {ql}, full {qf}");
    }

    #[test]
    fn decimates_closed_meshes_to_closed_manifolds() {
        let mesh = sample::noisy_sphere(24, 3);
        let (base, r) = decimate(&mesh, &ratio(32.0)).unwrap();
        assert!(
            base.face_count() <= 2 * r.target_faces && base.face_count() >= r.target_faces / 2,
            "{r:?}"
        );
        let v = validate(&base);
        assert!(v.is_watertight() && v.is_manifold() && v.genus == Some(0), "{v:?}");
        // Kept vertices sit at their quadrics' minima, not on input
        // vertices: on a sphere, where tangent planes meet, outside it.
        let sphere = sample::icosphere(24);
        let (base, _) = decimate(&sphere, &ratio(32.0)).unwrap();
        let on_input = base.positions.iter().filter(|p| sphere.positions.contains(p)).count();
        assert!(on_input < base.vertex_count() / 2, "{on_input} of {}", base.vertex_count());
        let outside = base.positions.iter().filter(|p| p.length() > 1.0 + 1e-4).count();
        assert!(outside > base.vertex_count() / 2, "{outside} of {}", base.vertex_count());
    }

    #[test]
    fn keeps_boundaries_of_open_meshes() {
        // A sphere with a cap removed has one boundary loop.
        let mut mesh = sample::icosphere(20);
        mesh.triangles.retain(|t| t.iter().any(|&i| mesh.positions[i as usize].y < 0.8));
        let before = validate(&mesh);
        let (base, _) = decimate(&mesh, &ratio(16.0)).unwrap();
        let after = validate(&base);
        assert_eq!(after.boundary_loops, before.boundary_loops);
        assert!(after.is_manifold());
        assert!(matches!(decimate(&mesh, &ratio(0.5)), Err(BakeError::Ratio { .. })));
        assert!(matches!(decimate(&mesh, &ratio(f32::NAN)), Err(BakeError::Ratio { .. })));
    }

    /// A range scan's worth of holes: a fine sphere with `1/every` of its
    /// faces removed at random.
    fn holed_sphere(every: usize) -> TriMesh {
        let mut mesh = sample::icosphere(64);
        let mut rng = umesh_core::SplitMix64::new(7);
        mesh.triangles.retain(|_| rng.below(every) != 0);
        cleanup(&mut mesh, &CleanupParams::default());
        mesh
    }

    #[test]
    fn holed_meshes_reach_the_face_budget() {
        // 1 face in 1000 or in 200 removed: 79 and 413 holes. Locked, the
        // second stopped at 2102 faces for a target of 1273 (measured).
        for (every, freed) in [(1000, false), (200, true)] {
            let mesh = holed_sphere(every);
            let (base, r) = decimate(&mesh, &ratio(64.0)).unwrap();
            let n = base.face_count();
            assert!(n * 100 <= r.target_faces * 103 && n * 100 >= r.target_faces * 97, "{r:?}");
            assert_eq!(r.boundaries_freed, freed, "{r:?}");
            assert_eq!(r.input_boundary_loops, validate(&mesh).boundary_loops);
            assert!(validate(&base).is_manifold());
        }
        // 1 in 40: 1757 holes, more than the budget can close; the report
        // says so instead of hiding it.
        let (base, r) = decimate(&holed_sphere(40), &ratio(64.0)).unwrap();
        assert!(r.boundaries_freed && base.face_count() > r.target_faces, "{r:?}");
        assert!(r.boundary_loops < r.input_boundary_loops / 10, "{r:?}");
    }

    #[test]
    fn meshes_of_one_to_three_faces_are_kept_as_they_are() {
        let tri = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let (base, r) = decimate(&tri, &ratio(64.0)).unwrap();
        assert_eq!((base.face_count(), r.target_faces), (1, 1));
        let quad = TriMesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y],
            vec![[0, 1, 2], [0, 2, 3]],
        );
        assert_eq!(decimate(&quad, &ratio(64.0)).unwrap().0.face_count(), 2);
        let mut open_tet = zoo::tetrahedron();
        open_tet.triangles.pop();
        assert_eq!(decimate(&open_tet, &ratio(1e6)).unwrap().0.face_count(), 3);
    }

    /// A big sphere and ten tiny ones far apart.
    fn spheres() -> TriMesh {
        let mut mesh = sample::icosphere(24);
        for k in 0..10 {
            let small = sample::icosphere(2);
            let off = mesh.vertex_count() as u32;
            let shift = Vec3::new(3.0 + k as f32, 0.0, 0.0);
            mesh.positions.extend(small.positions.iter().map(|p| *p * 0.05 + shift));
            mesh.triangles.extend(small.triangles.iter().map(|t| t.map(|i| i + off)));
        }
        mesh
    }

    #[test]
    fn every_component_keeps_faces_unless_dropping_is_allowed() {
        let mesh = spheres();
        for r in [64.0, 1e6] {
            let (base, parts, rep) = decimate_parts(&mesh, &ratio(r)).unwrap();
            let labels: std::collections::HashSet<u32> = parts.base.iter().copied().collect();
            assert_eq!(labels.len(), 11, "ratio {r}");
            assert_eq!(parts.base.len(), base.face_count());
            assert!(labels.iter().all(|l| parts.input.contains(l)));
            // Every base face of a part lies near that part's input faces
            // (at 1e6 the big sphere is a tetrahedron, far inside itself).
            for (t, &l) in base.triangles.iter().zip(&parts.base).filter(|_| r == 64.0) {
                let c = t.map(|i| base.positions[i as usize]).iter().sum::<Vec3>() / 3.0;
                let near = mesh
                    .triangles
                    .iter()
                    .zip(&parts.input)
                    .filter(|&(_, &k)| k == l)
                    .any(|(u, _)| mesh.positions[u[0] as usize].distance(c) < 0.3);
                assert!(near, "ratio {r}: a base face of part {l} is far from it");
            }
            let v = validate(&base);
            assert_eq!(v.components, 11, "ratio {r}: {rep:?}");
            assert!(v.is_watertight(), "ratio {r}");
            assert_eq!(rep.components, 11);
            assert_eq!(rep.components_dropped, 0);
            if r == 64.0 {
                // The restored components' faces come out of the budget.
                assert!(rep.components_restored > 0, "{rep:?}");
                assert!(rep.faces * 10 <= rep.target_faces * 11, "{rep:?}");
            }
        }
        let (base, rep) = decimate(
            &mesh,
            &DecimateParams { ratio: 1e6, allow_dropped_components: true, ..ratio(1.0) },
        )
        .unwrap();
        assert!(validate(&base).components < 11);
        assert!(rep.components_dropped > 0 && rep.components_restored == 0, "{rep:?}");
    }

    const SHEET_FREQUENCY: u32 = 64;

    /// A bumpy sphere and, beside it, a thin closed sheet (a sphere
    /// flattened to 0.05 % of its width, a cloth with two sides), whose
    /// sides global decimation collapses onto each other.
    fn sphere_and_sheet() -> TriMesh {
        let mut mesh = sample::noisy_sphere(48, 2);
        let sheet = sample::icosphere(SHEET_FREQUENCY);
        let off = mesh.vertex_count() as u32;
        let shift = Vec3::new(2.5, 0.0, 0.0);
        mesh.positions
            .extend(sheet.positions.iter().map(|p| *p * Vec3::new(1.0, 5e-4, 1.0) + shift));
        mesh.triangles.extend(sheet.triangles.iter().map(|t| t.map(|i| i + off)));
        mesh
    }

    #[test]
    fn thin_parts_are_mended_not_holed() {
        let mesh = sphere_and_sheet();
        let (base, parts, r) = decimate_parts(&mesh, &ratio(64.0)).unwrap();
        let v = validate(&base);
        assert!(v.is_watertight() && v.is_manifold(), "{r:?} {v:?}");
        assert_eq!(r.non_manifold_faces_dropped, 0, "{r:?}");
        assert!(r.components_mended >= 1, "{r:?}");
        let n = base.face_count();
        assert!(n * 100 <= r.target_faces * 103 && n * 100 >= r.target_faces * 97, "{r:?}");
        // The sheet keeps no more than its share of the budget.
        let sheet = parts.input[mesh.face_count() - 1];
        let sheet_faces = parts.base.iter().filter(|&&p| p == sheet).count();
        let share = (sample::icosphere(SHEET_FREQUENCY).face_count() as f32 / 64.0).ceil() as usize;
        assert!(sheet_faces <= share, "{sheet_faces} faces for a share of {share}");
    }

    #[test]
    fn a_cube_at_a_huge_ratio_stays_a_closed_solid() {
        let (base, _) = decimate(&zoo::cube(), &ratio(1e6)).unwrap();
        let v = validate(&base);
        assert!(base.face_count() >= 4 && v.is_watertight(), "{} faces", base.face_count());
    }
}
