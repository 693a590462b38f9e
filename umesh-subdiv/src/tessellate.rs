//! The tessellation operator and its forward and backward passes, sharing
//! one saved-state struct (STYLE.md rule 11).

use glam::Vec3;
use rayon::prelude::*;
use umesh_core::{LevelError, MicroTopology, TriMesh};

/// Chunk of micro-vertices per rayon task.
const CHUNK: usize = 8192;

/// `S`: each micro-vertex as a weighted sum of (at most) three base vertices,
/// with its transpose for the backward pass.
#[derive(Clone, Debug, PartialEq)]
pub struct Subdivision {
    /// Base vertices of each row.
    pub corners: Vec<[u32; 3]>,
    /// Weights of each row (sum to 1).
    pub weights: Vec<[f32; 3]>,
    /// `Sᵀ` as CSR: base vertex `b` has entries `t_offsets[b]..t_offsets[b+1]`.
    pub t_offsets: Vec<u32>,
    /// Micro-vertex of each `Sᵀ` entry.
    pub t_rows: Vec<u32>,
    /// Weight of each `Sᵀ` entry.
    pub t_weights: Vec<f32>,
}

impl Subdivision {
    /// The operator of a micro-topology.
    #[must_use]
    pub fn new(topo: &MicroTopology) -> Self {
        let n = topo.vertex_count();
        let nb = topo.base_vertex_count();
        let mut corners = Vec::with_capacity(n);
        let mut weights = Vec::with_capacity(n);
        for id in 0..n as u32 {
            let (c, w) = topo.weights(id);
            corners.push(c);
            weights.push(w);
        }
        let mut t_offsets = vec![0u32; nb + 1];
        for (c, w) in corners.iter().zip(&weights) {
            for k in 0..3 {
                if w[k] != 0.0 {
                    t_offsets[c[k] as usize + 1] += 1;
                }
            }
        }
        for b in 0..nb {
            t_offsets[b + 1] += t_offsets[b];
        }
        let mut fill = t_offsets.clone();
        let total = t_offsets[nb] as usize;
        let (mut t_rows, mut t_weights) = (vec![0u32; total], vec![0f32; total]);
        for (m, (c, w)) in corners.iter().zip(&weights).enumerate() {
            for k in 0..3 {
                if w[k] != 0.0 {
                    let slot = &mut fill[c[k] as usize];
                    t_rows[*slot as usize] = m as u32;
                    t_weights[*slot as usize] = w[k];
                    *slot += 1;
                }
            }
        }
        Self { corners, weights, t_offsets, t_rows, t_weights }
    }

    /// `out = S x` for per-base-vertex vectors.
    ///
    /// # Panics
    /// When the lengths do not match the operator.
    pub fn apply(&self, x: &[Vec3], out: &mut [Vec3]) {
        assert_eq!(out.len(), self.corners.len());
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
            for (j, o) in chunk.iter_mut().enumerate() {
                let m = c * CHUNK + j;
                let (k, w) = (self.corners[m], self.weights[m]);
                *o = x[k[0] as usize] * w[0] + x[k[1] as usize] * w[1] + x[k[2] as usize] * w[2];
            }
        });
    }

    /// `out = Sᵀ g` for per-micro-vertex vectors.
    ///
    /// # Panics
    /// When the lengths do not match the operator.
    pub fn apply_transpose(&self, g: &[Vec3], out: &mut [Vec3]) {
        assert_eq!(g.len(), self.corners.len());
        assert_eq!(out.len() + 1, self.t_offsets.len());
        out.par_iter_mut().enumerate().with_min_len(256).for_each(|(b, o)| {
            let range = self.t_offsets[b] as usize..self.t_offsets[b + 1] as usize;
            let mut acc = Vec3::ZERO;
            for (&m, &w) in self.t_rows[range.clone()].iter().zip(&self.t_weights[range]) {
                acc += g[m as usize] * w;
            }
            *o = acc;
        });
    }
}

/// State the forward pass leaves for the backward pass: the interpolated
/// (unnormalized) directions `S N` per micro-vertex.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Saved {
    /// `(S N)_m`.
    pub directions: Vec<Vec3>,
}

/// A level assignment made ready to tessellate: numbering, `S`, index
/// buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct Tessellation {
    topology: MicroTopology,
    subdivision: Subdivision,
    triangles: Vec<[u32; 3]>,
    triangle_faces: Vec<u32>,
}

impl Tessellation {
    /// The tessellation of `base` with one level per face.
    ///
    /// # Errors
    /// When the level assignment is not legal (see [`MicroTopology::new`]).
    pub fn new(base: &TriMesh, levels: Vec<u8>) -> Result<Self, LevelError> {
        Ok(Self::from_topology(MicroTopology::new(base, levels)?))
    }

    /// Every face at `level`.
    ///
    /// # Errors
    /// When `level` exceeds the maximum.
    pub fn uniform(base: &TriMesh, level: u8) -> Result<Self, LevelError> {
        Self::new(base, vec![level; base.triangles.len()])
    }

    /// The tessellation of an existing topology.
    #[must_use]
    pub fn from_topology(topology: MicroTopology) -> Self {
        let subdivision = Subdivision::new(&topology);
        let (mut triangles, mut triangle_faces) = (Vec::new(), Vec::new());
        topology.triangles_into(&mut triangles, &mut triangle_faces);
        Self { topology, subdivision, triangles, triangle_faces }
    }

    /// The numbering.
    #[must_use]
    pub fn topology(&self) -> &MicroTopology {
        &self.topology
    }

    /// The operator `S`.
    #[must_use]
    pub fn subdivision(&self) -> &Subdivision {
        &self.subdivision
    }

    /// Micro-vertices.
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.topology.vertex_count()
    }

    /// The micro-triangles (indices into the forward output).
    #[must_use]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The base face of each micro-triangle.
    #[must_use]
    pub fn triangle_faces(&self) -> &[u32] {
        &self.triangle_faces
    }

    /// `out_m = (S P)_m + (S N)_m · d_m`, with `P = V + O` the offset base
    /// positions and `N` the (detached) base directions; `saved` keeps `S N`.
    ///
    /// # Panics
    /// When a length does not match.
    pub fn forward(
        &self,
        base: &[Vec3],
        directions: &[Vec3],
        d: &[f32],
        saved: &mut Saved,
        out: &mut [Vec3],
    ) {
        let n = self.vertex_count();
        let nb = self.topology.base_vertex_count();
        assert!(
            base.len() == nb && directions.len() == nb,
            "one position and direction per base vertex"
        );
        assert!(d.len() == n && out.len() == n, "one displacement and output per micro-vertex");
        saved.directions.resize(n, Vec3::ZERO);
        let s = &self.subdivision;
        out.par_chunks_mut(CHUNK).zip(saved.directions.par_chunks_mut(CHUNK)).enumerate().for_each(
            |(c, (chunk, dirs))| {
                for (j, (o, dir)) in chunk.iter_mut().zip(dirs).enumerate() {
                    let m = c * CHUNK + j;
                    let (k, w) = (s.corners[m], s.weights[m]);
                    let [a, b, cc] = k.map(|i| i as usize);
                    let p = base[a] * w[0] + base[b] * w[1] + base[cc] * w[2];
                    *dir = directions[a] * w[0] + directions[b] * w[1] + directions[cc] * w[2];
                    *o = p + *dir * d[m];
                }
            },
        );
    }

    /// Given `g = ∂Φ/∂P` per micro-vertex, writes `∂Φ/∂O = Sᵀ g` and
    /// `∂Φ/∂d_m = ⟨(S N)_m, g_m⟩`.
    ///
    /// # Panics
    /// When a length does not match or `saved` is not from a forward pass of
    /// this tessellation.
    pub fn backward(
        &self,
        saved: &Saved,
        g: &[Vec3],
        grad_offsets: &mut [Vec3],
        grad_d: &mut [f32],
    ) {
        let n = self.vertex_count();
        assert!(saved.directions.len() == n && g.len() == n && grad_d.len() == n, "lengths");
        self.subdivision.apply_transpose(g, grad_offsets);
        grad_d.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
            for (j, o) in chunk.iter_mut().enumerate() {
                let m = c * CHUNK + j;
                *o = saved.directions[m].dot(g[m]);
            }
        });
    }
}
