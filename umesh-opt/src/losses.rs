//! The regularizers of the differentiable construction (Dou et al. 2024,
//! §3.4), each with its analytic gradient:
//!
//! - **Shell variance** `L_sv = mean_v var(d over P^v)`: for every base vertex
//!   `v`, the variance of the displacements of the micro-vertices of its
//!   incident faces, each micro-vertex counted once ([`ShellVariance`]).
//!   Small local variance lets the bounds — fitted per base vertex over
//!   exactly these micro-vertices — be tight.
//! - **Isotropy** `L_iso = mean_f var(|e₁|, |e₂|, |e₃|)` over the offset base
//!   triangles ([`isotropy_loss`]).
//!
//! Both are means, not the paper's sums: with sums, a base mesh of a few
//! thousand vertices makes the regularizers 10³× the L1 image loss at the
//! paper's weights (10 and 100), and the image loss rose while they fell
//! (nefertiti, BENCHMARKS.md). Means keep the weights independent of the
//! base mesh's size.
//!
//! Variances are population variances, `mean(x²) − mean(x)²`, computed
//! around the mean for accuracy.

use glam::Vec3;
use rayon::prelude::*;
use umesh_core::MicroTopology;

/// The micro-vertex sets `P^v` of every base vertex, built once per level
/// assignment.
#[derive(Clone, Debug)]
pub struct ShellVariance {
    /// `members[offsets[v] .. offsets[v + 1]]`: the distinct micro-vertices
    /// of the faces around base vertex `v`, ascending.
    offsets: Vec<usize>,
    members: Vec<u32>,
}

impl ShellVariance {
    /// The sets of `topology`.
    #[must_use]
    pub fn new(topology: &MicroTopology) -> Self {
        let nb = topology.base_vertex_count();
        let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); nb];
        for (f, t) in topology.base_triangles().iter().enumerate() {
            for &v in t {
                faces_of[v as usize].push(f as u32);
            }
        }
        let sets: Vec<Vec<u32>> = faces_of
            .par_iter()
            .map(|faces| {
                let mut s: Vec<u32> = faces
                    .iter()
                    .flat_map(|&f| topology.face_vertices(f as usize).iter().copied())
                    .collect();
                s.sort_unstable();
                s.dedup();
                s
            })
            .collect();
        let mut offsets = Vec::with_capacity(nb + 1);
        offsets.push(0);
        let mut members = Vec::with_capacity(sets.iter().map(Vec::len).sum());
        for s in sets {
            members.extend_from_slice(&s);
            offsets.push(members.len());
        }
        Self { offsets, members }
    }

    /// `L_sv` of the displacements `d`, with `weight · ∂L_sv/∂d` added to
    /// `grad`; returns the unweighted loss.
    ///
    /// # Panics
    /// When `grad` is shorter than `d` or a set refers past `d`.
    pub fn loss_and_grad(&self, d: &[f32], weight: f64, grad: &mut [f32]) -> f64 {
        assert!(grad.len() >= d.len(), "one gradient entry per displacement");
        let count = self.offsets.len().saturating_sub(1).max(1) as f64;
        let weight = weight / count;
        let mut loss = 0.0;
        for v in 0..self.offsets.len() - 1 {
            let set = &self.members[self.offsets[v]..self.offsets[v + 1]];
            if set.len() < 2 {
                continue;
            }
            let k = set.len() as f64;
            let mean = set.iter().map(|&m| f64::from(d[m as usize])).sum::<f64>() / k;
            let var =
                set.iter().map(|&m| (f64::from(d[m as usize]) - mean).powi(2)).sum::<f64>() / k;
            loss += var;
            let scale = weight * 2.0 / k;
            for &m in set {
                grad[m as usize] += (scale * (f64::from(d[m as usize]) - mean)) as f32;
            }
        }
        loss / count
    }
}

/// `L_iso` of the triangles over `positions`, with `weight · ∂L_iso/∂p`
/// added to `grad`; returns the unweighted loss.
///
/// # Panics
/// When `grad` and `positions` differ in length or a triangle refers past
/// them.
pub fn isotropy_loss(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    weight: f64,
    grad: &mut [Vec3],
) -> f64 {
    assert_eq!(grad.len(), positions.len(), "one gradient entry per position");
    let count = triangles.len().max(1) as f64;
    let weight = weight / count;
    let mut loss = 0.0;
    for t in triangles {
        let p = t.map(|i| positions[i as usize].as_dvec3());
        let e = [p[1] - p[0], p[2] - p[1], p[0] - p[2]];
        let len = e.map(|v| v.length());
        let mean = (len[0] + len[1] + len[2]) / 3.0;
        loss += len.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / 3.0;
        // ∂var/∂l_k = 2 (l_k − mean) / 3; ∂l_k/∂(end) = ±e_k / l_k.
        for k in 0..3 {
            if len[k] == 0.0 {
                continue;
            }
            let g = e[k] * (weight * 2.0 * (len[k] - mean) / 3.0 / len[k]);
            let (from, to) = (t[k] as usize, t[(k + 1) % 3] as usize);
            grad[to] += g.as_vec3();
            grad[from] -= g.as_vec3();
        }
    }
    loss / count
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::sample;

    #[test]
    fn shell_variance_gradient_matches_finite_differences() {
        let base = sample::icosphere(1);
        let topo = MicroTopology::uniform(&base, 2).unwrap();
        let sv = ShellVariance::new(&topo);
        let d: Vec<f32> =
            (0..topo.vertex_count()).map(|i| 0.05 * ((i as f32 * 0.7).sin())).collect();
        let mut g = vec![0f32; d.len()];
        let l0 = sv.loss_and_grad(&d, 1.0, &mut g);
        assert!(l0 > 0.0);
        let h = 1e-3f32;
        for m in [0usize, 7, 30, d.len() - 1] {
            let (mut a, mut b) = (d.clone(), d.clone());
            a[m] += h;
            b[m] -= h;
            let mut scratch = vec![0f32; d.len()];
            let fd = (sv.loss_and_grad(&a, 1.0, &mut scratch)
                - sv.loss_and_grad(&b, 1.0, &mut scratch))
                / (2.0 * f64::from(h));
            assert!(
                (fd - f64::from(g[m])).abs() <= 1e-4 * fd.abs().max(1e-3),
                "{m}: {fd} vs {}",
                g[m]
            );
        }
        // A constant displacement has no variance.
        let mut g = vec![0f32; d.len()];
        assert!(sv.loss_and_grad(&vec![0.3; d.len()], 1.0, &mut g) < 1e-12);
        // Each micro-vertex is counted once per base vertex: an interior
        // edge vertex of a level-1 face belongs to the sets of the two
        // corners of its edge, not twice to either.
        let topo1 = MicroTopology::uniform(&base, 1).unwrap();
        let sv1 = ShellVariance::new(&topo1);
        let set0 = &sv1.members[sv1.offsets[0]..sv1.offsets[1]];
        let mut dedup = set0.to_vec();
        dedup.dedup();
        assert_eq!(dedup.len(), set0.len());
        // Vertex 0 of an icosahedron: 5 faces of 6 micro-vertices, shared.
        assert_eq!(set0.len(), 1 + 5 + 5 + 5);
    }

    #[test]
    fn isotropy_gradient_matches_finite_differences() {
        let mut m = sample::icosphere(2);
        for (i, p) in m.positions.iter_mut().enumerate() {
            *p *= 1.0 + 0.1 * (i as f32 * 1.3).sin();
        }
        let mut g = vec![Vec3::ZERO; m.vertex_count()];
        let l0 = isotropy_loss(&m.positions, &m.triangles, 1.0, &mut g);
        assert!(l0 > 0.0);
        let h = 1e-3f32;
        for v in [0usize, 5, 17] {
            for axis in 0..3 {
                let (mut a, mut b) = (m.positions.clone(), m.positions.clone());
                a[v][axis] += h;
                b[v][axis] -= h;
                let mut s = vec![Vec3::ZERO; m.vertex_count()];
                let fd = (isotropy_loss(&a, &m.triangles, 1.0, &mut s)
                    - isotropy_loss(&b, &m.triangles, 1.0, &mut s))
                    / (2.0 * f64::from(h));
                let an = f64::from(g[v][axis]);
                assert!((fd - an).abs() <= 2e-3 * fd.abs().max(1e-4), "{v}/{axis}: {fd} vs {an}");
            }
        }
        // Equilateral triangles have no edge-length variance.
        let eq = [Vec3::ZERO, Vec3::X, Vec3::new(0.5, 3f32.sqrt() / 2.0, 0.0)];
        let mut g = vec![Vec3::ZERO; 3];
        assert!(isotropy_loss(&eq, &[[0, 1, 2]], 1.0, &mut g) < 1e-12);
    }
}
