//! Micro-mesh topology: subdivision levels per base face, the global
//! micro-vertex numbering, and the per-triangle value layouts of `.bary`.
//!
//! # Numbering
//!
//! Base vertices come first (`0..V`), then every micro-vertex that is new at
//! level 1, then those new at level 2, and so on: the vertices of level ℓ are
//! a prefix of those of level ℓ + 1 (Dou et al. 2024, §3.1). Within a level,
//! edge vertices come first (edges in [`EdgeTopology`] order, from the
//! edge's lower to its higher vertex id), then interior vertices (faces in
//! order, u-major within a face). A micro-vertex on a base edge is shared by
//! every face of that edge.
//!
//! # Mixed levels
//!
//! Neighbouring faces may differ by one level. The edge between a face of
//! level ℓ and one of level ℓ − 1 carries only the coarser face's vertices:
//! the finer face *decimates* it (NVIDIA's rule, `.bary` primitive flag bit
//! of that edge set): each of its odd edge micro-vertices snaps to the even
//! neighbour nearer to an end of the edge (the start corner of the edge on a
//! tie), which makes some of its micro-triangles degenerate; those are
//! dropped from the tessellation.
//!
//! # Layouts
//!
//! [`umajor_index`] and [`bird_index`] give a micro-vertex's slot in a
//! `.bary` triangle (docs/conventions.md). The bird curve visits sub-triangles
//! in the order W, M, U, V of NVIDIA's DispC1 split (corners
//! `(A, AB, CA)`, `(CA, BC, AB)`, `(AB, B, BC)`, `(BC, CA, C)`); each upright
//! triangle of level ℓ − 1 owns the three level-ℓ vertices at its edge
//! midpoints, in the order `(u, v+1)`, `(u+1, v+1)`, `(u+1, v)`.

use crate::{EdgeTopology, NONE, TriMesh};
use std::sync::OnceLock;

/// The highest subdivision level (the hardware limit).
pub const MAX_LEVEL: u8 = 5;

/// Micro-vertices of one triangle at `level`: `(2^L + 1)(2^L + 2) / 2`.
#[must_use]
pub const fn vertices_per_face(level: u8) -> usize {
    let n = 1usize << level;
    (n + 1) * (n + 2) / 2
}

/// Micro-triangles of one triangle at `level`: `4^L`.
#[must_use]
pub const fn triangles_per_face(level: u8) -> usize {
    1usize << (2 * level)
}

/// Slot of `(u, v)` in u-major order: `u·(N+2) − u(u+1)/2 + v`, `N = 2^L`.
///
/// # Panics
/// In debug builds, when `u + v > 2^level`.
#[must_use]
pub const fn umajor_index(u: u32, v: u32, level: u8) -> usize {
    let n = 1u32 << level;
    debug_assert!(u + v <= n);
    (u * (n + 2) - u * (u + 1) / 2 + v) as usize
}

/// The `(u, v)` of u-major slot `index` at `level`.
///
/// # Panics
/// When `index` is not below [`vertices_per_face`]`(level)`.
#[must_use]
pub fn umajor_coords(index: usize, level: u8) -> (u32, u32) {
    assert!(index < vertices_per_face(level), "slot {index} out of range at level {level}");
    let n = 1u32 << level;
    let mut u = 0;
    let mut start = 0usize;
    loop {
        let row = (n + 1 - u) as usize;
        if index < start + row {
            return (u, (index - start) as u32);
        }
        start += row;
        u += 1;
    }
}

/// Rank of each upright micro-triangle `(a, b)` (u-major slot at level ℓ)
/// along the bird curve, for ℓ = 0..MAX_LEVEL.
fn bird_ranks() -> &'static Vec<Vec<u32>> {
    static RANKS: OnceLock<Vec<Vec<u32>>> = OnceLock::new();
    RANKS.get_or_init(|| {
        (0..MAX_LEVEL)
            .map(|level| {
                let n = 1i64 << level;
                let mut ranks = vec![u32::MAX; vertices_per_face(level)];
                let mut next = 0u32;
                // Corners as (u, v) at level `level`; depth counts down to 0.
                let mut stack = vec![([(0i64, 0i64), (n, 0), (0, n)], level)];
                while let Some((t @ [a, b, c], depth)) = stack.pop() {
                    if depth == 0 {
                        // Upright: (u, v), (u + 1, v), (u, v + 1) in some order.
                        let (u, v) = (a.0.min(b.0).min(c.0), a.1.min(b.1).min(c.1));
                        let upright = t.iter().filter(|p| **p == (u, v)).count() == 1
                            && t.contains(&(u + 1, v))
                            && t.contains(&(u, v + 1));
                        if upright {
                            ranks[umajor_index(u as u32, v as u32, level)] = next;
                            next += 1;
                        }
                        continue;
                    }
                    let mid = |p: (i64, i64), q: (i64, i64)| ((p.0 + q.0) / 2, (p.1 + q.1) / 2);
                    let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
                    // Pushed in reverse so that W, M, U, V pop in that order.
                    stack.push(([bc, ca, c], depth - 1));
                    stack.push(([ab, b, bc], depth - 1));
                    stack.push(([ca, bc, ab], depth - 1));
                    stack.push(([a, ab, ca], depth - 1));
                }
                ranks
            })
            .collect()
    })
}

/// The level at which micro-vertex `(u, v)` of a level-`level` grid first
/// appears (0 for the corners).
#[must_use]
pub fn vertex_level(u: u32, v: u32, level: u8) -> u8 {
    let n = 1u32 << level;
    let w = n - u - v;
    if u == n || v == n || w == n {
        return 0;
    }
    let tz = (u | v | w).trailing_zeros().min(u32::from(level));
    level - tz as u8
}

/// Slot of `(u, v)` in bird-curve order at `level` (docs/conventions.md).
///
/// # Panics
/// When `level > MAX_LEVEL` or `u + v > 2^level`.
#[must_use]
pub fn bird_index(u: u32, v: u32, level: u8) -> usize {
    assert!(level <= MAX_LEVEL && u + v <= 1 << level);
    let l = vertex_level(u, v, level);
    let shift = level - l;
    let (u, v) = (u >> shift, v >> shift);
    if l == 0 {
        return if u == 1 {
            1
        } else if v == 1 {
            2
        } else {
            0
        };
    }
    // Owner: the upright level-(l−1) triangle at (u/2, v/2); which of its
    // three midpoints this is follows from the odd coordinates.
    let edge = if u & 1 == 0 {
        0
    } else if v & 1 == 1 {
        1
    } else {
        2
    };
    let rank = bird_ranks()[usize::from(l - 1)][umajor_index(u >> 1, v >> 1, l - 1)];
    vertices_per_face(l - 1) + 3 * rank as usize + edge
}

/// Why a level assignment was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LevelError {
    /// One level per base face is needed.
    #[error("{got} levels for {faces} faces")]
    Count {
        /// Faces of the base mesh.
        faces: usize,
        /// Levels given.
        got: usize,
    },
    /// A level above [`MAX_LEVEL`].
    #[error("face {face} has level {level}; the maximum is {MAX_LEVEL}")]
    TooHigh {
        /// The face.
        face: u32,
        /// Its level.
        level: u8,
    },
    /// Two faces sharing an edge differ by more than one level.
    #[error("faces {a} (level {la}) and {b} (level {lb}) share an edge and differ by more than 1")]
    Difference {
        /// One face.
        a: u32,
        /// Its level.
        la: u8,
        /// The other face.
        b: u32,
        /// Its level.
        lb: u8,
    },
    /// A triangle index of the base mesh is out of range.
    #[error("face {face} has an index out of range")]
    BadIndex {
        /// The face.
        face: u32,
    },
    /// A base face repeats a vertex (clean the mesh first).
    #[error("face {face} repeats a vertex; remove degenerate faces first")]
    Degenerate {
        /// The face.
        face: u32,
    },
}

/// Where a micro-vertex is defined: a face and its coordinates at the
/// vertex's own level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MicroVertex {
    /// A face the vertex belongs to ([`NONE`] for an unreferenced base vertex).
    pub face: u32,
    /// `u` at resolution `2^level`.
    pub u: u32,
    /// `v` at resolution `2^level`.
    pub v: u32,
    /// The level at which the vertex is new (0 for base vertices).
    pub level: u8,
}

/// The micro-mesh skeleton of a base mesh under a level assignment.
#[derive(Clone, Debug, PartialEq)]
pub struct MicroTopology {
    levels: Vec<u8>,
    base_vertices: u32,
    /// `level_ends[ℓ]`: micro-vertices of level ≤ ℓ.
    level_ends: Vec<u32>,
    face_offsets: Vec<u32>,
    /// Global id of every slot of every face, u-major at the face's level.
    face_ids: Vec<u32>,
    /// Per face, bit k set when edge k is decimated.
    decimated: Vec<u8>,
    origins: Vec<MicroVertex>,
    parents: Vec<[u32; 2]>,
    /// Corner indices of every base face.
    triangles: Vec<[u32; 3]>,
}

impl MicroTopology {
    /// Every face at `level`.
    ///
    /// # Errors
    /// When `level > MAX_LEVEL` or an index is out of range.
    pub fn uniform(mesh: &TriMesh, level: u8) -> Result<Self, LevelError> {
        Self::new(mesh, vec![level; mesh.triangles.len()])
    }

    /// The topology of `mesh` with one level per face.
    ///
    /// # Errors
    /// When the levels are not one per face, a level exceeds [`MAX_LEVEL`],
    /// two faces sharing an edge differ by more than one, or an index is out
    /// of range.
    pub fn new(mesh: &TriMesh, levels: Vec<u8>) -> Result<Self, LevelError> {
        let nf = mesh.triangles.len();
        let nv = mesh.positions.len() as u32;
        if levels.len() != nf {
            return Err(LevelError::Count { faces: nf, got: levels.len() });
        }
        if let Some(f) = mesh.triangles.iter().position(|t| t.iter().any(|&i| i >= nv)) {
            return Err(LevelError::BadIndex { face: f as u32 });
        }
        if let Some(f) = mesh.triangles.iter().position(|&[a, b, c]| a == b || b == c || a == c) {
            return Err(LevelError::Degenerate { face: f as u32 });
        }
        if let Some(f) = levels.iter().position(|&l| l > MAX_LEVEL) {
            return Err(LevelError::TooHigh { face: f as u32, level: levels[f] });
        }
        let topo = EdgeTopology::new(mesh);
        let ne = topo.edge_count();
        // Edge level: the lowest level among the edge's faces.
        let mut edge_level = vec![u8::MAX; ne];
        for e in 0..ne {
            let hes = topo.half_edges(e);
            let (mut lo, mut hi) = (u8::MAX, 0u8);
            let (mut flo, mut fhi) = (0, 0);
            for &he in hes {
                let f = he / 3;
                let l = levels[f as usize];
                if l < lo {
                    (lo, flo) = (l, f);
                }
                if l >= hi {
                    (hi, fhi) = (l, f);
                }
            }
            if hi > lo + 1 {
                return Err(LevelError::Difference { a: flo, la: lo, b: fhi, lb: hi });
            }
            edge_level[e] = lo;
        }
        let max_level = levels.iter().copied().max().unwrap_or(0);
        let stride = usize::from(MAX_LEVEL) + 1;
        let mut edge_first = vec![NONE; ne * stride];

        let mut face_offsets = Vec::with_capacity(nf + 1);
        face_offsets.push(0u32);
        for &l in &levels {
            face_offsets
                .push(face_offsets.last().copied().unwrap_or(0) + vertices_per_face(l) as u32);
        }
        let mut face_ids = vec![NONE; *face_offsets.last().unwrap_or(&0) as usize];

        let mut origins: Vec<MicroVertex> =
            (0..nv).map(|_| MicroVertex { face: NONE, u: 0, v: 0, level: 0 }).collect();
        for (f, t) in mesh.triangles.iter().enumerate() {
            for (k, &c) in t.iter().enumerate() {
                if origins[c as usize].face == NONE {
                    let (u, v) = [(0, 0), (1, 0), (0, 1)][k];
                    origins[c as usize] = MicroVertex { face: f as u32, u, v, level: 0 };
                }
            }
        }
        let mut parents = vec![[NONE; 2]; nv as usize];
        let mut level_ends = vec![nv];
        let mut next = nv;

        let ctx = Lookup {
            triangles: &mesh.triangles,
            topo: &topo,
            levels: &levels,
            face_offsets: &face_offsets,
        };
        for l in 1..=max_level {
            let half = 1u32 << (l - 1);
            for e in 0..ne {
                if edge_level[e] < l {
                    continue;
                }
                edge_first[e * stride + usize::from(l)] = next;
                let he = topo.half_edges(e)[0];
                let (f, k) = (he / 3, (he % 3) as usize);
                let forward = mesh.triangles[f as usize][k] == topo.edges[e][0];
                let n = 1u32 << l;
                for j in 0..half {
                    let s = 2 * j + 1;
                    let i = if forward { s } else { n - s };
                    let (u, v) = edge_point(k, i, n);
                    origins.push(MicroVertex { face: f, u, v, level: l });
                    let p = |s: u32| ctx.edge_id(e, s, l, &edge_first);
                    parents.push([p(s - 1), p(s + 1)]);
                    next += 1;
                }
            }
            for f in 0..nf {
                let lf = levels[f];
                if lf < l {
                    continue;
                }
                let n = 1u32 << l;
                let shift = lf - l;
                for u in 1..n {
                    for v in 1..n - u {
                        let w = n - u - v;
                        if (u | v | w) & 1 == 0 {
                            continue;
                        }
                        let slot =
                            face_offsets[f] as usize + umajor_index(u << shift, v << shift, lf);
                        face_ids[slot] = next;
                        origins.push(MicroVertex { face: f as u32, u, v, level: l });
                        let [(pu, pv), (qu, qv)] = midpoint_parents(u, v, w);
                        parents.push([
                            ctx.id_at(f, pu, pv, l, &edge_first, &face_ids),
                            ctx.id_at(f, qu, qv, l, &edge_first, &face_ids),
                        ]);
                        next += 1;
                    }
                }
            }
            level_ends.push(next);
        }

        // Corners and edges, with decimated edges snapped.
        let mut decimated = vec![0u8; nf];
        for f in 0..nf {
            let lf = levels[f];
            let n = 1u32 << lf;
            for k in 0..3 {
                let e = topo.face_edges[f][k];
                if e != NONE && edge_level[e as usize] < lf {
                    decimated[f] |= 1 << k;
                }
            }
            for u in 0..=n {
                for v in 0..=n - u {
                    let slot = face_offsets[f] as usize + umajor_index(u, v, lf);
                    if face_ids[slot] != NONE {
                        continue;
                    }
                    // Only boundary slots are still unassigned here.
                    let (k, i) = edge_position(u, v, n).unwrap_or((2, n - v));
                    let i = if decimated[f] & (1 << k) != 0 && i % 2 == 1 {
                        if i > n / 2 { i + 1 } else { i - 1 }
                    } else {
                        i
                    };
                    let (su, sv) = edge_point(k, i, n);
                    face_ids[slot] = ctx.id_at(f, su, sv, lf, &edge_first, &face_ids);
                }
            }
        }
        Ok(Self {
            levels,
            base_vertices: nv,
            level_ends,
            face_offsets,
            face_ids,
            decimated,
            origins,
            parents,
            triangles: mesh.triangles.clone(),
        })
    }

    /// Levels, one per base face.
    #[must_use]
    pub fn levels(&self) -> &[u8] {
        &self.levels
    }

    /// Base faces per level `0..=MAX_LEVEL` (the histogram every report
    /// prints).
    #[must_use]
    pub fn level_histogram(&self) -> [usize; MAX_LEVEL as usize + 1] {
        let mut h = [0usize; MAX_LEVEL as usize + 1];
        for &l in &self.levels {
            h[usize::from(l)] += 1;
        }
        h
    }

    /// The highest level of any face.
    #[must_use]
    pub fn max_level(&self) -> u8 {
        (self.level_ends.len() - 1) as u8
    }

    /// The base mesh's triangles.
    #[must_use]
    pub fn base_triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Vertices of the base mesh.
    #[must_use]
    pub fn base_vertex_count(&self) -> usize {
        self.base_vertices as usize
    }

    /// All micro-vertices.
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.origins.len()
    }

    /// Micro-vertices of level ≤ `level` (a prefix of the numbering).
    #[must_use]
    pub fn vertex_count_at(&self, level: u8) -> usize {
        let l = usize::from(level).min(self.level_ends.len() - 1);
        self.level_ends[l] as usize
    }

    /// Global ids of face `f`'s slots, u-major at its level (decimated edge
    /// slots hold the id of the vertex they snap to).
    #[must_use]
    pub fn face_vertices(&self, f: usize) -> &[u32] {
        &self.face_ids[self.face_offsets[f] as usize..self.face_offsets[f + 1] as usize]
    }

    /// Global id of `(u, v)` in face `f` at the face's level.
    ///
    /// # Panics
    /// When `u + v` exceeds the face's `2^level`.
    #[must_use]
    pub fn vertex_id(&self, f: usize, u: u32, v: u32) -> u32 {
        self.face_vertices(f)[umajor_index(u, v, self.levels[f])]
    }

    /// Where micro-vertex `id` is defined.
    #[must_use]
    pub fn origin(&self, id: u32) -> MicroVertex {
        self.origins[id as usize]
    }

    /// The two vertices whose midpoint micro-vertex `id` is (`None` for a
    /// base vertex).
    #[must_use]
    pub fn parents(&self, id: u32) -> Option<[u32; 2]> {
        let p = self.parents[id as usize];
        (p[0] != NONE).then_some(p)
    }

    /// Bit k set when face `f` decimates its edge k (its neighbour there is
    /// one level lower): the `.bary` primitive flags.
    #[must_use]
    pub fn primitive_flags(&self, f: usize) -> u8 {
        self.decimated[f]
    }

    /// Barycentric weights `(w, u, v) / 2^L` of micro-vertex `id` over the
    /// corners of its defining face, and that face's corner vertex ids.
    #[must_use]
    pub fn weights(&self, id: u32) -> ([u32; 3], [f32; 3]) {
        let o = self.origins[id as usize];
        if o.face == NONE {
            return ([id, id, id], [1.0, 0.0, 0.0]);
        }
        let n = (1u32 << o.level) as f32;
        let w = (1u32 << o.level) - o.u - o.v;
        (self.triangles[o.face as usize], [w as f32 / n, o.u as f32 / n, o.v as f32 / n])
    }

    /// Interpolates per-base-vertex `data` at micro-vertex `id` with its
    /// barycentric [`weights`](Self::weights) — the one definition of
    /// "the value of a base-vertex quantity at a micro-vertex" that baking,
    /// the shell and the optimizer's start share (`umesh-subdiv`'s `S`
    /// operator holds the same weights as a sparse matrix, tested equal).
    #[must_use]
    pub fn interpolate<T>(&self, id: u32, data: &[T]) -> T
    where
        T: Copy + std::ops::Mul<f32, Output = T> + std::ops::Add<Output = T>,
    {
        let (c, w) = self.weights(id);
        data[c[0] as usize] * w[0] + data[c[1] as usize] * w[1] + data[c[2] as usize] * w[2]
    }

    /// Appends the micro-triangles (counter-clockwise like their base face,
    /// degenerate ones of decimated edges dropped) to `out`, and the base
    /// face of each to `faces`.
    pub fn triangles_into(&self, out: &mut Vec<[u32; 3]>, faces: &mut Vec<u32>) {
        for f in 0..self.levels.len() {
            let l = self.levels[f];
            let n = 1u32 << l;
            let ids = self.face_vertices(f);
            let id = |u: u32, v: u32| ids[umajor_index(u, v, l)];
            let mut push = |t: [u32; 3]| {
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    out.push(t);
                    faces.push(f as u32);
                }
            };
            for u in 0..n {
                for v in 0..n - u {
                    push([id(u, v), id(u + 1, v), id(u, v + 1)]);
                    if u + v + 1 < n {
                        push([id(u + 1, v), id(u + 1, v + 1), id(u, v + 1)]);
                    }
                }
            }
        }
    }

    /// The micro-triangles as a new vector (see [`MicroTopology::triangles_into`]).
    #[must_use]
    pub fn triangles(&self) -> Vec<[u32; 3]> {
        let (mut out, mut faces) = (Vec::new(), Vec::new());
        self.triangles_into(&mut out, &mut faces);
        out
    }
}

/// Micro-triangles of one face at `level` whose edges in `decimated` (bit
/// k: edge k) are decimated: `4^L` minus the triangles that the snapped edge
/// vertices make degenerate, the count [`MicroTopology::triangles_into`]
/// emits for that face. A table built once by running the snap rule.
///
/// # Panics
/// When `level` exceeds [`MAX_LEVEL`] or `decimated` has bits above 2.
#[must_use]
pub fn decimated_triangles_per_face(level: u8, decimated: u8) -> usize {
    static TABLE: OnceLock<Vec<[usize; 8]>> = OnceLock::new();
    assert!(level <= MAX_LEVEL && decimated < 8, "level {level}, edge mask {decimated}");
    let table = TABLE.get_or_init(|| {
        (0..=MAX_LEVEL)
            .map(|l| {
                let mut row = [0usize; 8];
                for (mask, slot) in row.iter_mut().enumerate() {
                    *slot = count_snapped(l, mask as u8);
                }
                row
            })
            .collect()
    });
    table[usize::from(level)][usize::from(decimated)]
}

/// The snap rule of [`MicroTopology::new`] on one face: where each grid
/// point goes, then the triangles whose corners stay distinct.
fn count_snapped(level: u8, mask: u8) -> usize {
    let n = 1u32 << level;
    let snap = |u: u32, v: u32| -> (u32, u32) {
        match edge_position(u, v, n) {
            Some((k, i)) if mask & (1 << k) != 0 && i % 2 == 1 => {
                edge_point(k, if i > n / 2 { i + 1 } else { i - 1 }, n)
            }
            _ => (u, v),
        }
    };
    let mut count = 0;
    for u in 0..n {
        for v in 0..n - u {
            let mut tris = vec![[(u, v), (u + 1, v), (u, v + 1)]];
            if u + v + 1 < n {
                tris.push([(u + 1, v), (u + 1, v + 1), (u, v + 1)]);
            }
            for t in tris {
                let [a, b, c] = t.map(|(u, v)| snap(u, v));
                if a != b && b != c && a != c {
                    count += 1;
                }
            }
        }
    }
    count
}

/// The base edge that micro-vertex `(u, v)` of a face at resolution
/// `n = 2^L` lies on, and its position along that edge from the edge's
/// start corner — the one definition of the `(u, v)` ↔ base-edge mapping:
/// edge 0 (`v = 0`) runs from W, edge 1 (`w = 0`) from U, edge 2 (`u = 0`)
/// from V, so position `i` is `u`, `v` and `n − v` respectively. A corner
/// belongs to the edge that starts at it (position 0). `None` inside the
/// face.
#[must_use]
pub fn edge_position(u: u32, v: u32, n: u32) -> Option<(usize, u32)> {
    let w = n - u - v;
    if v == 0 && w != 0 {
        Some((0, u))
    } else if w == 0 && u != 0 {
        Some((1, v))
    } else if u == 0 {
        Some((2, n - v))
    } else {
        None
    }
}

/// The grid point `i` steps along edge `k` of a face at resolution `n`,
/// from the edge's start corner (the inverse of [`edge_position`]).
#[must_use]
pub fn edge_point(k: usize, i: u32, n: u32) -> (u32, u32) {
    match k {
        0 => (i, 0),
        1 => (n - i, i),
        _ => (0, n - i),
    }
}

/// The two grid points whose midpoint is `(u, v)` (exactly two of u, v, w odd).
fn midpoint_parents(u: u32, v: u32, w: u32) -> [(u32, u32); 2] {
    if u & 1 == 1 && v & 1 == 1 {
        [(u + 1, v - 1), (u - 1, v + 1)]
    } else if u & 1 == 1 {
        let _ = w;
        [(u - 1, v), (u + 1, v)]
    } else {
        [(u, v - 1), (u, v + 1)]
    }
}

/// Lookups while the numbering is being built.
struct Lookup<'a> {
    triangles: &'a [[u32; 3]],
    topo: &'a EdgeTopology,
    levels: &'a [u8],
    face_offsets: &'a [u32],
}

impl Lookup<'_> {
    /// Id of the edge point at canonical parameter `s` (from the edge's lo
    /// vertex) at resolution `2^res`.
    fn edge_id(&self, e: usize, s: u32, res: u8, edge_first: &[u32]) -> u32 {
        let n = 1u32 << res;
        let [lo, hi] = self.topo.edges[e];
        if s == 0 {
            return lo;
        }
        if s == n {
            return hi;
        }
        let tz = s.trailing_zeros() as u8;
        let level = res - tz;
        let s = s >> tz;
        edge_first[e * (usize::from(MAX_LEVEL) + 1) + usize::from(level)] + (s - 1) / 2
    }

    /// Id of grid point `(u, v)` of face `f` at resolution `2^res`.
    fn id_at(
        &self,
        f: usize,
        u: u32,
        v: u32,
        res: u8,
        edge_first: &[u32],
        face_ids: &[u32],
    ) -> u32 {
        let n = 1u32 << res;
        let w = n - u - v;
        let t = self.triangles[f];
        if w == n {
            return t[0];
        }
        if u == n {
            return t[1];
        }
        if v == n {
            return t[2];
        }
        match edge_position(u, v, n) {
            Some((k, i)) => {
                let e = self.topo.face_edges[f][k] as usize;
                let s = if t[k] == self.topo.edges[e][0] { i } else { n - i };
                self.edge_id(e, s, res, edge_first)
            }
            None => {
                let lf = self.levels[f];
                let shift = lf - res;
                face_ids[self.face_offsets[f] as usize + umajor_index(u << shift, v << shift, lf)]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{validate, zoo};

    #[test]
    fn counts_per_face() {
        let v: Vec<usize> = (0..=5).map(vertices_per_face).collect();
        assert_eq!(v, vec![3, 6, 15, 45, 153, 561]);
        assert_eq!(triangles_per_face(4), 256);
    }

    #[test]
    fn umajor_round_trips() {
        for l in 0..=5 {
            let n = 1u32 << l;
            let mut seen = vec![false; vertices_per_face(l)];
            for u in 0..=n {
                for v in 0..=n - u {
                    let i = umajor_index(u, v, l);
                    assert!(!seen[i]);
                    seen[i] = true;
                    assert_eq!(umajor_coords(i, l), (u, v));
                }
            }
        }
        // Slots 0..4 run up the W→V edge at level 2.
        assert_eq!((0..5).map(|v| umajor_index(0, v, 2)).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn bird_golden_values() {
        let l1 = [((0, 0), 0), ((2, 0), 1), ((0, 2), 2), ((0, 1), 3), ((1, 1), 4), ((1, 0), 5)];
        for ((u, v), i) in l1 {
            assert_eq!(bird_index(u, v, 1), i, "L=1 ({u},{v})");
        }
        let l2 = [
            ((0, 0), 0),
            ((0, 1), 6),
            ((0, 2), 3),
            ((0, 3), 12),
            ((0, 4), 2),
            ((1, 0), 8),
            ((1, 1), 7),
            ((1, 2), 14),
            ((1, 3), 13),
            ((2, 0), 5),
            ((2, 1), 9),
            ((2, 2), 4),
            ((3, 0), 11),
            ((3, 1), 10),
            ((4, 0), 1),
        ];
        for ((u, v), i) in l2 {
            assert_eq!(bird_index(u, v, 2), i, "L=2 ({u},{v})");
        }
    }

    #[test]
    fn bird_is_a_hierarchical_permutation() {
        for l in 0..=5u8 {
            let n = 1u32 << l;
            let mut seen = vec![false; vertices_per_face(l)];
            for u in 0..=n {
                for v in 0..=n - u {
                    let i = bird_index(u, v, l);
                    assert!(!seen[i], "L={l}: slot {i} twice");
                    seen[i] = true;
                    // Hierarchy: vertices of level ℓ occupy the slots of
                    // level ℓ's count, with the same index as at level ℓ.
                    let vl = vertex_level(u, v, l);
                    assert!(i < vertices_per_face(vl));
                    if l > 0 && u % 2 == 0 && v % 2 == 0 {
                        assert_eq!(i, bird_index(u / 2, v / 2, l - 1));
                    }
                }
            }
        }
    }

    #[test]
    fn uniform_counts_follow_the_formula() {
        for (name, mesh) in zoo::closed_manifolds() {
            let v = mesh.vertex_count();
            let e = validate(&mesh).edges;
            let f = mesh.face_count();
            for l in 0..=4u8 {
                let t = MicroTopology::uniform(&mesh, l).unwrap();
                let n = 1usize << l;
                // Per edge n − 1 vertices, per face (n − 1)(n − 2) / 2.
                let expect = v + e * (n - 1) + f * (n - 1) * n.saturating_sub(2) / 2;
                assert_eq!(t.vertex_count(), expect, "{name} L={l}");
                assert_eq!(t.triangles().len(), f * triangles_per_face(l), "{name} L={l}");
                for k in 0..=l {
                    let prefix = MicroTopology::uniform(&mesh, k).unwrap();
                    assert_eq!(t.vertex_count_at(k), prefix.vertex_count(), "{name}");
                }
            }
        }
    }

    #[test]
    fn level_prefix_property() {
        let mesh = zoo::torus(5, 4);
        let coarse = MicroTopology::uniform(&mesh, 2).unwrap();
        let fine = MicroTopology::uniform(&mesh, 3).unwrap();
        for f in 0..mesh.face_count() {
            for u in 0..=4 {
                for v in 0..=4 - u {
                    assert_eq!(coarse.vertex_id(f, u, v), fine.vertex_id(f, 2 * u, 2 * v));
                }
            }
        }
    }

    #[test]
    fn bad_levels_are_refused() {
        let cube = zoo::cube();
        assert!(matches!(MicroTopology::new(&cube, vec![1; 3]), Err(LevelError::Count { .. })));
        assert!(matches!(MicroTopology::uniform(&cube, 6), Err(LevelError::TooHigh { .. })));
        let mut levels = vec![0u8; 12];
        levels[0] = 2;
        assert!(matches!(MicroTopology::new(&cube, levels), Err(LevelError::Difference { .. })));
        let mut bad = zoo::tetrahedron();
        bad.triangles[1] = [0, 0, 3];
        assert!(matches!(MicroTopology::uniform(&bad, 1), Err(LevelError::Degenerate { face: 1 })));
    }
}
