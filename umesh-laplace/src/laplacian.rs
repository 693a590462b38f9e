//! Laplacian assembly: the fixed sparsity pattern of `A = c₀I + c₁L` built
//! once per topology, and edge weights (uniform or cotangent) refilled into
//! it from positions (Pinkall & Polthier 1993; large-steps' convention, see
//! the crate docs).

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use glam::Vec3;
use umesh_core::{EdgeTopology, NONE, TriMesh};

/// Edge weights of the Laplacian.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Weights {
    /// `w_ij = 1` per distinct edge (combinatorial Laplacian).
    Uniform,
    /// `w_ij = cot α_ij + cot β_ij` (not halved).
    #[default]
    Cotangent,
}

/// The CSC pattern of a full symmetric `n × n` matrix with a diagonal entry
/// in every column and an off-diagonal pair per mesh edge, rows sorted.
#[derive(Clone, Debug)]
pub struct Pattern {
    /// Matrix order (vertex count).
    pub n: usize,
    /// Column pointers, length `n + 1`.
    pub col_ptr: Vec<usize>,
    /// Row indices.
    pub row_idx: Vec<usize>,
    /// Position of each diagonal entry in the value array.
    pub diag: Vec<usize>,
    /// Per edge `(lo, hi)`: positions of `(hi, lo)` (lower) and `(lo, hi)` (upper).
    pub edge_pos: Vec<[usize; 2]>,
    /// The edges, as in [`EdgeTopology::edges`].
    pub edges: Vec<[u32; 2]>,
    /// For each face and edge `k`, the edge id (or [`NONE`]).
    pub face_edges: Vec<[u32; 3]>,
    /// The faces the weights are computed from.
    pub triangles: Vec<[u32; 3]>,
}

impl Pattern {
    /// The pattern of `mesh`'s vertex–edge graph.
    ///
    /// # Panics
    /// When a triangle index is out of range (validate first).
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.positions.len();
        assert!(
            mesh.triangles.iter().flatten().all(|&i| (i as usize) < n),
            "triangle index out of range"
        );
        let topo = EdgeTopology::new(mesh);
        let mut upper = vec![0usize; n];
        let mut lower = vec![0usize; n];
        for &[lo, hi] in &topo.edges {
            upper[hi as usize] += 1;
            lower[lo as usize] += 1;
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        col_ptr.push(0);
        for j in 0..n {
            col_ptr.push(col_ptr[j] + upper[j] + 1 + lower[j]);
        }
        let nnz = col_ptr[n];
        let mut row_idx = vec![0usize; nnz];
        let diag: Vec<usize> = (0..n).map(|j| col_ptr[j] + upper[j]).collect();
        let mut up: Vec<usize> = col_ptr[..n].to_vec();
        let mut low: Vec<usize> = diag.iter().map(|d| d + 1).collect();
        let mut edge_pos = Vec::with_capacity(topo.edges.len());
        for j in 0..n {
            row_idx[diag[j]] = j;
        }
        // Edges are sorted by (lo, hi): each column's upper rows (lo) and
        // lower rows (hi) arrive in ascending order.
        for &[lo, hi] in &topo.edges {
            let (lo, hi) = (lo as usize, hi as usize);
            let pu = up[hi];
            up[hi] += 1;
            row_idx[pu] = lo;
            let pl = low[lo];
            low[lo] += 1;
            row_idx[pl] = hi;
            edge_pos.push([pl, pu]);
        }
        Self {
            n,
            col_ptr,
            row_idx,
            diag,
            edge_pos,
            edges: topo.edges,
            face_edges: topo.face_edges,
            triangles: mesh.triangles.clone(),
        }
    }

    /// Number of stored entries (`n + 2E`).
    #[must_use]
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// The pattern as a faer symbolic matrix.
    #[must_use]
    pub fn symbolic(&self) -> SymbolicSparseColMat<usize> {
        // The arrays are sorted and duplicate-free by construction.
        SymbolicSparseColMat::new_checked(
            self.n,
            self.n,
            self.col_ptr.clone(),
            None,
            self.row_idx.clone(),
        )
    }

    /// Fills `values` (length [`Pattern::nnz`]) with `c₀I + c₁L` for the
    /// given edge weights.
    ///
    /// # Panics
    /// When `values` or `weights` do not have those lengths.
    pub fn fill(&self, weights: &[f64], c0: f64, c1: f64, values: &mut [f64]) {
        assert_eq!(values.len(), self.nnz());
        assert_eq!(weights.len(), self.edges.len());
        for &d in &self.diag {
            values[d] = c0;
        }
        for (e, &[lo, hi]) in self.edges.iter().enumerate() {
            let w = c1 * weights[e];
            let [pl, pu] = self.edge_pos[e];
            values[pl] = -w;
            values[pu] = -w;
            values[self.diag[lo as usize]] += w;
            values[self.diag[hi as usize]] += w;
        }
    }
}

/// Per-edge weights of the Laplacian of `pattern`'s mesh at `positions`,
/// written into `out` (length = edge count).
///
/// # Panics
/// When `out` does not have one entry per edge.
pub fn edge_weights(pattern: &Pattern, positions: &[Vec3], weights: Weights, out: &mut [f64]) {
    assert_eq!(out.len(), pattern.edges.len());
    match weights {
        Weights::Uniform => out.fill(1.0),
        Weights::Cotangent => {
            out.fill(0.0);
            for (t, fe) in pattern.triangles.iter().zip(&pattern.face_edges) {
                let p = t.map(|i| positions[i as usize].as_dvec3());
                // Edge k runs from corner k to k+1; the corner opposite it is k+2.
                let len2 = [0, 1, 2].map(|k| (p[(k + 1) % 3] - p[k]).length_squared());
                let len = len2.map(f64::sqrt);
                let s = 0.5 * (len[0] + len[1] + len[2]);
                let heron = s * (s - len[0]) * (s - len[1]) * (s - len[2]);
                let area = heron.max(1e-12).sqrt();
                for k in 0..3 {
                    let e = fe[k];
                    if e != NONE {
                        out[e as usize] +=
                            (len2[(k + 1) % 3] + len2[(k + 2) % 3] - len2[k]) / (4.0 * area);
                    }
                }
            }
        }
    }
}

/// The Laplacian `L = D − W` of `mesh` as a full symmetric CSC matrix.
///
/// # Panics
/// When a triangle index is out of range.
#[must_use]
pub fn laplacian(mesh: &TriMesh, weights: Weights) -> SparseColMat<usize, f64> {
    let pattern = Pattern::new(mesh);
    let mut w = vec![0.0; pattern.edges.len()];
    edge_weights(&pattern, &mesh.positions, weights, &mut w);
    let mut values = vec![0.0; pattern.nnz()];
    pattern.fill(&w, 0.0, 1.0, &mut values);
    SparseColMat::new(pattern.symbolic(), values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::zoo;

    #[test]
    fn zoo_laplacians_are_symmetric_with_zero_row_sums() {
        for (name, mesh) in zoo::all() {
            for w in [Weights::Uniform, Weights::Cotangent] {
                let l = laplacian(&mesh, w);
                let dense = l.to_dense();
                let n = mesh.vertex_count();
                for i in 0..n {
                    let mut sum = 0.0;
                    for j in 0..n {
                        assert_eq!(dense[(i, j)], dense[(j, i)], "{name} {w:?}");
                        sum += dense[(i, j)];
                    }
                    assert!(
                        sum.abs() < 1e-9 * (1.0 + dense[(i, i)].abs()),
                        "{name} {w:?} row {i}: {sum}"
                    );
                }
            }
        }
    }

    #[test]
    fn right_angle_weights() {
        // A right isosceles triangle: cot 90° = 0, cot 45° = 1.
        let m = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let p = Pattern::new(&m);
        let mut w = vec![0.0; 3];
        edge_weights(&p, &m.positions, Weights::Cotangent, &mut w);
        // Edges sorted: (0,1) opposite corner 2 (45°), (0,2) opposite 1 (45°), (1,2) opposite 0 (90°).
        assert!(
            (w[0] - 1.0).abs() < 1e-12 && (w[1] - 1.0).abs() < 1e-12 && w[2].abs() < 1e-12,
            "{w:?}"
        );
    }

    #[test]
    fn obtuse_gives_negative_and_degenerate_stays_finite() {
        let m = TriMesh::new(
            vec![Vec3::ZERO, Vec3::new(2.0, 0.0, 0.0), Vec3::new(1.0, 0.1, 0.0)],
            vec![[0, 1, 2]],
        );
        let p = Pattern::new(&m);
        let mut w = vec![0.0; 3];
        edge_weights(&p, &m.positions, Weights::Cotangent, &mut w);
        assert!(w[0] < 0.0, "edge opposite the obtuse corner: {w:?}");
        let flat =
            TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::new(0.5, 0.0, 0.0)], vec![[0, 1, 2]]);
        let p = Pattern::new(&flat);
        edge_weights(&p, &flat.positions, Weights::Cotangent, &mut w);
        assert!(w.iter().all(|x| x.is_finite()), "{w:?}");
    }
}
