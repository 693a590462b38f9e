//! Derived topology as explicit values: edges with their incident faces,
//! face neighbours across each edge, vertex one-rings, vertex normals.
//!
//! Edges are built by a counting sort on the smaller endpoint followed by a
//! tiny sort inside each bucket, which is linear in the number of faces and
//! gives every edge a deterministic id: edges are ordered by `(lo, hi)`.

use crate::{Lists, TriMesh};
use glam::{DVec3, Vec3};

/// Marker for "no element" in index arrays (no neighbour, no edge).
pub const NONE: u32 = u32::MAX;

/// Undirected edges of a mesh with the faces incident to each.
///
/// Faces with an out-of-range index are left out entirely; a face with a
/// repeated index contributes only its non-degenerate edges (its
/// `face_edges` entry for a collapsed edge is [`NONE`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdgeTopology {
    /// Edge endpoints, `lo < hi`, sorted lexicographically.
    pub edges: Vec<[u32; 2]>,
    /// CSR offsets into `incidences`: edge `e` has `incidences[offsets[e]..offsets[e + 1]]`.
    pub offsets: Vec<u32>,
    /// Incident half-edges, each `3 * face + k` for edge `k` of `face`,
    /// in increasing order per edge.
    pub incidences: Vec<u32>,
    /// For face `f` and edge `k` (from corner `k` to corner `(k+1) % 3`),
    /// the edge id, or [`NONE`].
    pub face_edges: Vec<[u32; 3]>,
}

impl EdgeTopology {
    /// Builds the edge topology of `mesh`.
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        let nv = mesh.positions.len();
        let nf = mesh.triangles.len();
        let valid = |t: &[u32; 3]| t.iter().all(|&i| (i as usize) < nv);
        // Count half-edges per smaller endpoint.
        let mut start = vec![0u32; nv + 1];
        for t in mesh.triangles.iter().filter(|t| valid(t)) {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a != b {
                    start[a.min(b) as usize + 1] += 1;
                }
            }
        }
        for i in 0..nv {
            start[i + 1] += start[i];
        }
        let total = start[nv] as usize;
        let mut fill = start.clone();
        // (hi, half-edge) per bucket.
        let mut slots = vec![(0u32, 0u32); total];
        for (f, t) in mesh.triangles.iter().enumerate() {
            if !valid(t) {
                continue;
            }
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a != b {
                    let lo = a.min(b) as usize;
                    slots[fill[lo] as usize] = (a.max(b), 3 * f as u32 + k as u32);
                    fill[lo] += 1;
                }
            }
        }
        let mut edges = Vec::with_capacity(total / 2 + 1);
        let mut offsets = Vec::with_capacity(total / 2 + 2);
        let mut incidences = Vec::with_capacity(total);
        let mut face_edges = vec![[NONE; 3]; nf];
        for lo in 0..nv {
            let bucket = &mut slots[start[lo] as usize..start[lo + 1] as usize];
            bucket.sort_unstable();
            let mut i = 0;
            while i < bucket.len() {
                let hi = bucket[i].0;
                let e = edges.len() as u32;
                edges.push([lo as u32, hi]);
                offsets.push(incidences.len() as u32);
                while i < bucket.len() && bucket[i].0 == hi {
                    let he = bucket[i].1;
                    incidences.push(he);
                    face_edges[(he / 3) as usize][(he % 3) as usize] = e;
                    i += 1;
                }
            }
        }
        offsets.push(incidences.len() as u32);
        Self { edges, offsets, incidences, face_edges }
    }

    /// Number of edges.
    #[must_use]
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Incident half-edges (`3 * face + k`) of edge `e`.
    #[must_use]
    pub fn half_edges(&self, e: usize) -> &[u32] {
        &self.incidences[self.offsets[e] as usize..self.offsets[e + 1] as usize]
    }

    /// Number of faces incident to edge `e` (counting a face once per use).
    #[must_use]
    pub fn valence(&self, e: usize) -> usize {
        (self.offsets[e + 1] - self.offsets[e]) as usize
    }

    /// Whether half-edge `he` of `mesh` runs from the edge's `lo` to `hi`.
    #[must_use]
    pub fn is_forward(mesh: &TriMesh, he: u32) -> bool {
        let t = mesh.triangles[(he / 3) as usize];
        let k = (he % 3) as usize;
        t[k] < t[(k + 1) % 3]
    }

    /// For each face and edge `k`, the face on the other side when that edge
    /// has exactly two incident faces, else [`NONE`] (boundary or
    /// non-manifold edge).
    #[must_use]
    pub fn face_neighbours(&self) -> Vec<[u32; 3]> {
        let mut out = vec![[NONE; 3]; self.face_edges.len()];
        for e in 0..self.edges.len() {
            if let &[h0, h1] = self.half_edges(e) {
                out[(h0 / 3) as usize][(h0 % 3) as usize] = h1 / 3;
                out[(h1 / 3) as usize][(h1 % 3) as usize] = h0 / 3;
            }
        }
        out
    }
}

/// Vertex one-rings: neighbouring vertices and incident faces, one list
/// per vertex.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexRings {
    /// Neighbouring vertices of each vertex, sorted ascending.
    pub neighbours: Lists,
    /// Incident faces of each vertex, ascending.
    pub faces: Lists,
}

impl VertexRings {
    /// One-rings of `mesh` from its edges.
    #[must_use]
    pub fn new(mesh: &TriMesh, edges: &EdgeTopology) -> Self {
        let nv = mesh.positions.len();
        let ends = edges.edges.iter().flat_map(|&[a, b]| [(a, b), (b, a)]);
        let mut neighbours = Lists::from_pairs(nv, ends);
        for v in 0..nv {
            neighbours.of_mut(v).sort_unstable();
        }
        // Each face once per distinct vertex; faces with an index out of
        // range are skipped.
        let valid = |t: &[u32; 3]| t.iter().all(|&i| (i as usize) < nv);
        let incidences =
            mesh.triangles.iter().enumerate().filter(|(_, t)| valid(t)).flat_map(|(f, t)| {
                (0..3).filter(|&k| !t[..k].contains(&t[k])).map(move |k| (t[k], f as u32))
            });
        Self { neighbours, faces: Lists::from_pairs(nv, incidences) }
    }

    /// Neighbouring vertices of `v`.
    #[must_use]
    pub fn neighbours_of(&self, v: usize) -> &[u32] {
        self.neighbours.of(v)
    }

    /// Faces incident to `v`.
    #[must_use]
    pub fn faces_of(&self, v: usize) -> &[u32] {
        self.faces.of(v)
    }
}

/// Area-weighted vertex normals: the normalized sum of the incident faces'
/// `(p1 − p0) × (p2 − p0)`, accumulated in `f64`; zero for a vertex with no
/// incident face of non-zero area.
///
/// # Panics
/// When a triangle index is out of range.
#[must_use]
pub fn vertex_normals(mesh: &TriMesh) -> Vec<Vec3> {
    let mut acc = vec![DVec3::ZERO; mesh.positions.len()];
    for (f, t) in mesh.triangles.iter().enumerate() {
        let n = mesh.face_cross(f);
        for &v in t {
            acc[v as usize] += n;
        }
    }
    acc.iter().map(|n| n.normalize_or_zero().as_vec3()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zoo;

    #[test]
    fn every_zoo_mesh_has_consistent_edge_tables() {
        for (name, mesh) in zoo::all() {
            let topo = EdgeTopology::new(&mesh);
            // Each half-edge appears in exactly one edge, and face_edges points back.
            for e in 0..topo.edge_count() {
                let [lo, hi] = topo.edges[e];
                assert!(lo < hi, "{name}");
                for &he in topo.half_edges(e) {
                    let t = mesh.triangles[(he / 3) as usize];
                    let k = (he % 3) as usize;
                    let (a, b) = (t[k], t[(k + 1) % 3]);
                    assert_eq!([a.min(b), a.max(b)], [lo, hi], "{name}");
                    assert_eq!(topo.face_edges[(he / 3) as usize][k], e as u32, "{name}");
                }
            }
            let rings = VertexRings::new(&mesh, &topo);
            let degree_sum: usize =
                (0..mesh.vertex_count()).map(|v| rings.neighbours_of(v).len()).sum();
            assert_eq!(degree_sum, 2 * topo.edge_count(), "{name}");
        }
    }

    #[test]
    fn neighbours_are_symmetric_on_the_torus() {
        let mesh = zoo::torus(6, 4);
        let topo = EdgeTopology::new(&mesh);
        let nb = topo.face_neighbours();
        for (f, n) in nb.iter().enumerate() {
            for &g in n {
                assert_ne!(g, NONE);
                assert!(nb[g as usize].contains(&(f as u32)));
            }
        }
    }

    #[test]
    fn cube_normals_point_outward() {
        let cube = zoo::cube();
        let n = vertex_normals(&cube);
        for (p, n) in cube.positions.iter().zip(&n) {
            let out = (*p - Vec3::splat(0.5)).normalize();
            assert!(n.dot(out) > 0.9, "{p} {n}");
        }
    }
}
