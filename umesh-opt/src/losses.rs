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
//! and ours, the shading fit's objective: **shading normals**
//! `L_n = mean_v |n_v − t_v|²` with an anchor to the start
//! ([`NormalMatch`]), and the original's vertices on the micro-surface,
//! `L_s = mean r² / e²` ([`SurfaceFit`]).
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
use umesh_core::{Lists, MicroTopology, TriMesh};

/// The micro-vertex sets `P^v` of every base vertex, built once per level
/// assignment.
#[derive(Clone, Debug)]
pub struct ShellVariance {
    /// Base vertex `v`'s list: the distinct micro-vertices of the faces
    /// around it, ascending.
    members: Lists,
    /// Micro-vertex `m`'s list: the base vertices whose sets hold it (with
    /// two members or more), ascending, so that its gradient sums their
    /// terms in the order a loop over the sets adds them.
    owners: Lists,
}

impl ShellVariance {
    /// The sets of `topology`.
    #[must_use]
    pub fn new(topology: &MicroTopology) -> Self {
        let nb = topology.base_vertex_count();
        let corners = Lists::corners(topology.base_triangles(), nb);
        let sets: Vec<Vec<u32>> = (0..nb)
            .into_par_iter()
            .map(|v| {
                let mut s: Vec<u32> = corners
                    .of(v)
                    .iter()
                    .flat_map(|&c| topology.face_vertices((c / 3) as usize).iter().copied())
                    .collect();
                s.sort_unstable();
                s.dedup();
                s
            })
            .collect();
        let pairs =
            sets.iter().enumerate().flat_map(|(v, s)| s.iter().map(move |&m| (v as u32, m)));
        let members = Lists::from_pairs(nb, pairs.clone());
        let owned = pairs.filter(|&(v, _)| sets[v as usize].len() >= 2).map(|(v, m)| (m, v));
        let owners = Lists::from_pairs(topology.vertex_count(), owned);
        Self { members, owners }
    }

    /// `L_sv` of the displacements `d`, with `weight · ∂L_sv/∂d` added to
    /// `grad`; returns the unweighted loss.
    ///
    /// # Panics
    /// When `grad` is shorter than `d` or a set refers past `d`.
    ///
    /// The sets' means and variances are computed in parallel, and each
    /// micro-vertex's gradient sums its sets' terms in the sets' order:
    /// the bits of a loop over the sets, for any thread count.
    pub fn loss_and_grad(&self, d: &[f32], weight: f64, grad: &mut [f32]) -> f64 {
        assert!(grad.len() >= d.len(), "one gradient entry per displacement");
        let count = self.members.keys().max(1) as f64;
        let weight = weight / count;
        let members = &self.members;
        // Per base vertex, its set's mean and its gradient's scale.
        let (mut stats, mut variances) = (Vec::new(), Vec::new());
        (0..members.keys())
            .into_par_iter()
            .with_min_len(16)
            .map(|v| {
                let set = members.of(v);
                if set.len() < 2 {
                    return ((0.0, 0.0), None);
                }
                let k = set.len() as f64;
                let mean = set.iter().map(|&m| f64::from(d[m as usize])).sum::<f64>() / k;
                let var =
                    set.iter().map(|&m| (f64::from(d[m as usize]) - mean).powi(2)).sum::<f64>() / k;
                ((mean, weight * 2.0 / k), Some(var))
            })
            .unzip_into_vecs(&mut stats, &mut variances);
        let loss: f64 = variances.iter().flatten().fold(0.0, |sum, v| sum + v);
        let (owners, stats) = (&self.owners, &stats);
        grad[..d.len().min(owners.keys())].par_iter_mut().enumerate().with_min_len(4096).for_each(
            |(m, g)| {
                let x = f64::from(d[m]);
                for &v in owners.of(m) {
                    let (mean, scale) = stats[v as usize];
                    *g += (scale * (x - mean)) as f32;
                }
            },
        );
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

/// Shading normals to match: for every micro-vertex, the unit normal the
/// original is shaded with at the corresponding point of its surface (its
/// area-weighted vertex normals interpolated there and normalized, as the
/// renderer shades it). The micro-mesh's own vertex normals (area-weighted
/// sums of its faces' cross products, the renderer's definition) are pulled
/// towards them: `L_n = mean_v |n_v − t_v|²` over the vertices with a
/// target.
///
/// The renders' L1 reaches the same goal only through pixels, one sample
/// each, where a sub-pixel micro-triangle's shading is mostly aliasing
/// noise; this term gives every micro-vertex, seen or not, the direction its
/// normal should turn (BENCHMARKS.md, "Differentiable construction,
/// session 8").
#[derive(Clone, Debug)]
pub struct NormalMatch {
    triangles: Vec<[u32; 3]>,
    /// Per vertex: the faces around it, each with the corner the vertex is
    /// (`face · 3 + corner`).
    corners: Lists,
    /// Unit targets; zero for a vertex without one.
    targets: Vec<Vec3>,
    count: usize,
    /// Where the vertices started, the anchor's weight and its length unit.
    start: Vec<Vec3>,
    anchor: f32,
    unit: f32,
}

/// The two parts of [`NormalMatch::loss_and_grad`]'s loss, unweighted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NormalLoss {
    /// `mean |n − t|²` over the vertices with a target.
    pub normal: f64,
    /// The anchor, `anchor · mean |p − s|² / e²` (0 without one).
    pub anchor: f64,
}

impl NormalLoss {
    /// Both parts.
    #[must_use]
    pub fn total(self) -> f64 {
        self.normal + self.anchor
    }
}

impl NormalMatch {
    /// The term over `triangles` (vertex ids below `targets.len()`), with
    /// one target per vertex (zero: none).
    ///
    /// # Panics
    /// When a triangle refers past `targets`.
    #[must_use]
    pub fn new(triangles: &[[u32; 3]], targets: Vec<Vec3>) -> Self {
        Self::anchored(triangles, targets, Vec::new(), 0.0)
    }

    /// [`new`](Self::new) plus an anchor `anchor · mean_v |p_v − s_v|² / e²`
    /// to the positions `start` (`e`: their mean edge length): normals do
    /// not see a surface drifting as a whole.
    ///
    /// # Panics
    /// When a triangle refers past `targets`, or `start` is neither empty
    /// nor one per vertex.
    #[must_use]
    pub fn anchored(
        triangles: &[[u32; 3]],
        targets: Vec<Vec3>,
        start: Vec<Vec3>,
        anchor: f32,
    ) -> Self {
        assert!(start.is_empty() || start.len() == targets.len(), "one start per vertex");
        let unit = if start.is_empty() {
            1.0
        } else {
            let sum: f64 = triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| start[i as usize]);
                    f64::from((b - a).length() + (c - b).length() + (a - c).length())
                })
                .sum();
            (sum / (3 * triangles.len().max(1)) as f64).max(1e-30) as f32
        };
        let n = targets.len();
        let corners = Lists::corners(triangles, n);
        let count = targets.iter().filter(|t| **t != Vec3::ZERO).count();
        Self { triangles: triangles.to_vec(), corners, targets, count, start, anchor, unit }
    }

    /// The anchor's length unit: the start's mean edge length (1 without
    /// an anchor).
    #[must_use]
    pub fn unit(&self) -> f32 {
        self.unit
    }

    fn around(&self, v: usize) -> &[u32] {
        self.corners.of(v)
    }

    /// `L_n` (and the anchor) at `positions`, with `weight` times their
    /// gradient added to `grad`; returns both parts, unweighted.
    /// Deterministic for any thread count.
    ///
    /// # Panics
    /// When `positions` or `grad` do not have one entry per vertex.
    pub fn loss_and_grad(&self, positions: &[Vec3], weight: f64, grad: &mut [Vec3]) -> NormalLoss {
        let n = self.targets.len();
        assert!(positions.len() == n && grad.len() == n, "one entry per vertex");
        let cross: Vec<Vec3> = self
            .triangles
            .par_iter()
            .with_min_len(4096)
            .map(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                (b - a).cross(c - a)
            })
            .collect();
        // Per vertex: the loss and ∂L/∂s_v of the unnormalized sum s_v.
        let scale = (weight / self.count.max(1) as f64) as f32;
        let per_vertex: Vec<(f64, Vec3)> = (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(|v| {
                let t = self.targets[v];
                if t == Vec3::ZERO {
                    return (0.0, Vec3::ZERO);
                }
                let s: Vec3 = self.around(v).iter().map(|&c| cross[(c / 3) as usize]).sum();
                let len = s.length();
                if len <= f32::MIN_POSITIVE {
                    return (0.0, Vec3::ZERO);
                }
                let nrm = s / len;
                let r = nrm - t;
                // ∂|n − t|²/∂n = 2 r; ∂n/∂s = (I − n nᵀ) / |s|.
                let g_n = 2.0 * scale * r;
                (f64::from(r.length_squared()), (g_n - nrm * nrm.dot(g_n)) / len)
            })
            .collect();
        let mut anchor_loss = 0.0;
        if !self.start.is_empty() && self.anchor > 0.0 {
            let k = self.anchor / (self.unit * self.unit * n.max(1) as f32);
            let kw = k * weight as f32;
            anchor_loss = grad
                .par_iter_mut()
                .zip(positions.par_iter().zip(self.start.par_iter()))
                .with_min_len(4096)
                .map(|(g, (p, s))| {
                    let d = *p - *s;
                    *g += 2.0 * kw * d;
                    f64::from(k * d.length_squared())
                })
                .sum::<f64>();
        }
        // ∂L/∂c_f: the sum over the face's corners.
        let g_cross: Vec<Vec3> = self
            .triangles
            .par_iter()
            .with_min_len(4096)
            .map(|t| t.iter().map(|&v| per_vertex[v as usize].1).sum())
            .collect();
        // c = (b − a) × (c − a): ∂/∂b = (c − a) × g, ∂/∂c = g × (b − a).
        grad.par_iter_mut().enumerate().with_min_len(4096).for_each(|(v, out)| {
            for &c in self.around(v) {
                let (f, k) = ((c / 3) as usize, (c % 3) as usize);
                let g = g_cross[f];
                let [a, b, cc] = self.triangles[f].map(|i| positions[i as usize]);
                let (e1, e2) = (b - a, cc - a);
                let (gb, gc) = (e2.cross(g), g.cross(e1));
                *out += match k {
                    0 => -gb - gc,
                    1 => gb,
                    _ => gc,
                };
            }
        });
        let normal = per_vertex.iter().map(|p| p.0).sum::<f64>() / self.count.max(1) as f64;
        NormalLoss { normal, anchor: anchor_loss }
    }
}

/// The original's vertices on the micro-surface: for every vertex `x` of
/// the original with a corresponding micro-face, the point-to-plane distance
/// `r = n · (Σ b_k p_k − x)` to that face, the face, the barycentrics `b` of
/// the closest point and the face's unit normal `n` taken once, at the
/// start; `L_s = weight · mean r² / e²` (`e`: the start's mean micro-edge,
/// the anchor's unit).
///
/// A micro-mesh cast onto the original interpolates it: its vertices lie on
/// the original's facets, and the original's own vertices, where its
/// outlines turn, stand above the chords between them (nefertiti: of the
/// 16 evaluation views' pixels that only one render covers, the original
/// covers 546 and the micro-mesh 61). This term lets the micro-surface pass
/// through them in the least-squares sense instead (BENCHMARKS.md,
/// "Differentiable construction, session 10").
#[derive(Clone, Debug)]
pub struct SurfaceFit {
    /// Per point with a match: the micro-face's corners, the barycentrics,
    /// the face's unit normal and the point, in the order of the faces'
    /// first corners (so that both passes of
    /// [`SurfaceFit::loss_and_grad`] run through the micro-vertices in
    /// order instead of jumping about them).
    samples: Vec<Sample>,
    /// Per micro-vertex: `sample · 3 + corner` for the samples on the
    /// faces around it, in the points' order (the order the gradient's
    /// terms are summed in).
    refs: Lists,
    /// Per point with a match, in the points' order: its sample (the
    /// order the loss is summed in).
    order: Vec<u32>,
    weight: f32,
    unit: f32,
}

/// A point of [`SurfaceFit`]: its micro-face's corners, barycentrics and
/// unit normal, and the point.
type Sample = ([u32; 3], [f32; 3], Vec3, Vec3);

impl SurfaceFit {
    /// The term for `points` (with their unit `normals`) on `micro`: each
    /// point matched to its closest point on `micro` when that is within
    /// `unit` and on a face within 60° of the point's normal (a point of
    /// another part or of the other side of a thin part has no match).
    ///
    /// # Panics
    /// When `normals` does not have one entry per point.
    #[must_use]
    pub fn new(micro: &TriMesh, points: &[Vec3], normals: &[Vec3], weight: f32, unit: f32) -> Self {
        assert_eq!(points.len(), normals.len(), "one normal per point");
        let surface = umesh_query::Surface::new(micro);
        let found: Vec<Option<Sample>> = points
            .par_iter()
            .zip(normals.par_iter())
            .with_min_len(1024)
            .map_init(umesh_query::Scratch::default, |scratch, (&x, &nx)| {
                let hit = surface.closest_point(x, scratch)?;
                if hit.distance_squared > unit * unit {
                    return None;
                }
                let t = micro.triangles[hit.face as usize];
                let [a, b, c] = t.map(|i| micro.positions[i as usize]);
                let n = (b - a).cross(c - a).normalize_or_zero();
                if n.dot(nx) < 0.5 {
                    return None;
                }
                Some((t, crate::diff::barycentric(hit.point, a, b, c), n, x))
            })
            .collect();
        let matched: Vec<Sample> = found.into_iter().flatten().collect();
        let mut by_face: Vec<u32> = (0..matched.len() as u32).collect();
        by_face.sort_by_key(|&i| matched[i as usize].0[0]);
        let mut order = vec![0u32; matched.len()];
        for (j, &i) in by_face.iter().enumerate() {
            order[i as usize] = j as u32;
        }
        let samples = by_face.iter().map(|&i| matched[i as usize]).collect();
        let pairs = matched
            .iter()
            .zip(&order)
            .flat_map(|(s, &j)| s.0.iter().enumerate().map(move |(k, &v)| (v, j * 3 + k as u32)));
        let refs = Lists::from_pairs(micro.vertex_count(), pairs);
        Self { samples, refs, order, weight, unit }
    }

    /// Points with a match.
    #[must_use]
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no point has a match.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// `L_s` at `positions`, with `scale` times its gradient added to
    /// `grad`. Deterministic for any thread count.
    ///
    /// # Panics
    /// When `positions` or `grad` do not have one entry per micro-vertex.
    pub fn loss_and_grad(&self, positions: &[Vec3], scale: f64, grad: &mut [Vec3]) -> f64 {
        let nv = self.refs.keys();
        assert!(positions.len() == nv && grad.len() == nv, "one entry per vertex");
        let r: Vec<f32> = self
            .samples
            .par_iter()
            .with_min_len(4096)
            .map(|(t, b, n, x)| {
                let p = positions[t[0] as usize] * b[0]
                    + positions[t[1] as usize] * b[1]
                    + positions[t[2] as usize] * b[2];
                n.dot(p - *x)
            })
            .collect();
        let k = self.weight / (self.unit * self.unit * self.samples.len().max(1) as f32);
        let kg = 2.0 * k * scale as f32;
        grad.par_iter_mut().enumerate().with_min_len(4096).for_each(|(v, g)| {
            for &c in self.refs.of(v) {
                let (i, corner) = ((c / 3) as usize, (c % 3) as usize);
                let (_, b, n, _) = &self.samples[i];
                *g += *n * (kg * r[i] * b[corner]);
            }
        });
        self.order.iter().map(|&j| f64::from(k * r[j as usize] * r[j as usize])).sum()
    }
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
        let set0 = sv1.members.of(0);
        let mut dedup = set0.to_vec();
        dedup.dedup();
        assert_eq!(dedup.len(), set0.len());
        // Vertex 0 of an icosahedron: 5 faces of 6 micro-vertices, shared.
        assert_eq!(set0.len(), 1 + 5 + 5 + 5);
    }

    /// The loop over the sets that [`ShellVariance::loss_and_grad`]
    /// computes in parallel.
    fn shell_variance_by_sets(sv: &ShellVariance, d: &[f32], weight: f64, grad: &mut [f32]) -> f64 {
        let count = sv.members.keys().max(1) as f64;
        let weight = weight / count;
        let mut loss = 0.0;
        for v in 0..sv.members.keys() {
            let set = sv.members.of(v);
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

    #[test]
    fn shell_variance_has_the_bits_of_a_loop_over_the_sets() {
        // Adaptive levels (sets of different sizes), a gradient that
        // already holds something, and 1, 2 and 5 threads.
        let base = sample::icosphere(2);
        let levels: Vec<u8> = (0..base.face_count()).map(|f| [2, 3][f % 2]).collect();
        let topo = MicroTopology::new(&base, levels).unwrap();
        let sv = ShellVariance::new(&topo);
        let d: Vec<f32> =
            (0..topo.vertex_count()).map(|i| 0.05 * (i as f32 * 0.37).sin().powi(3)).collect();
        let start: Vec<f32> = (0..d.len()).map(|i| 1e-3 * (i as f32 * 1.3).cos()).collect();
        let mut want = start.clone();
        let loss = shell_variance_by_sets(&sv, &d, 10.0, &mut want);
        for threads in [1, 2, 5] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut got = start.clone();
            let l = pool.install(|| sv.loss_and_grad(&d, 10.0, &mut got));
            assert_eq!(l.to_bits(), loss.to_bits(), "{threads} threads");
            assert!(got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{threads}");
        }
    }

    #[test]
    fn surface_fit_gradient_matches_finite_differences() {
        // The micro-surface: a bumpy sphere; the points: a sphere's
        // vertices a little outside it, with their normals.
        let mut m = sample::icosphere(2);
        for (i, p) in m.positions.iter_mut().enumerate() {
            *p *= 1.0 + 0.02 * (i as f32 * 1.7).sin();
        }
        let points: Vec<Vec3> = sample::icosphere(3).positions.iter().map(|p| *p * 1.01).collect();
        let normals: Vec<Vec3> = points.iter().map(|p| p.normalize()).collect();
        let fit = SurfaceFit::new(&m, &points, &normals, 2.0, 0.5);
        assert_eq!(fit.len(), points.len(), "every point is matched");
        let mut g = vec![Vec3::ZERO; m.vertex_count()];
        let l0 = fit.loss_and_grad(&m.positions, 1.0, &mut g);
        assert!(l0 > 0.0);
        let h = 1e-3f32;
        for v in [0usize, 3, 11, 25, 41] {
            for axis in 0..3 {
                let (mut a, mut b) = (m.positions.clone(), m.positions.clone());
                a[v][axis] += h;
                b[v][axis] -= h;
                let mut s = vec![Vec3::ZERO; m.vertex_count()];
                let fd = (fit.loss_and_grad(&a, 1.0, &mut s) - fit.loss_and_grad(&b, 1.0, &mut s))
                    / (2.0 * f64::from(h));
                let an = f64::from(g[v][axis]);
                assert!((fd - an).abs() <= 1e-2 * fd.abs().max(1e-3), "{v}/{axis}: {fd} vs {an}");
            }
        }
        // Points on the micro-surface cost nothing; points too far or
        // facing away have no match.
        let own = SurfaceFit::new(&m, &m.positions, &umesh_core::vertex_normals(&m), 2.0, 0.5);
        let mut g = vec![Vec3::ZERO; m.vertex_count()];
        assert!(own.loss_and_grad(&m.positions, 1.0, &mut g) < 1e-10);
        let far: Vec<Vec3> = points.iter().map(|p| *p * 3.0).collect();
        assert!(SurfaceFit::new(&m, &far, &normals, 1.0, 0.5).is_empty());
        let away: Vec<Vec3> = normals.iter().map(|n| -*n).collect();
        assert!(SurfaceFit::new(&m, &points, &away, 1.0, 0.5).is_empty());
    }

    #[test]
    fn normal_match_gradient_matches_finite_differences() {
        let mut m = sample::icosphere(2);
        for (i, p) in m.positions.iter_mut().enumerate() {
            *p *= 1.0 + 0.05 * (i as f32 * 1.7).sin();
        }
        // Targets: the unperturbed sphere's normals, one vertex without.
        let mut targets: Vec<Vec3> =
            sample::icosphere(2).positions.iter().map(|p| p.normalize()).collect();
        targets[3] = Vec3::ZERO;
        let nm = NormalMatch::new(&m.triangles, targets);
        let mut g = vec![Vec3::ZERO; m.vertex_count()];
        let l0 = nm.loss_and_grad(&m.positions, 1.0, &mut g).total();
        assert!(l0 > 0.0);
        let h = 1e-3f32;
        for v in [0usize, 3, 11, 40] {
            for axis in 0..3 {
                let (mut a, mut b) = (m.positions.clone(), m.positions.clone());
                a[v][axis] += h;
                b[v][axis] -= h;
                let mut s = vec![Vec3::ZERO; m.vertex_count()];
                let fd = (nm.loss_and_grad(&a, 1.0, &mut s).total()
                    - nm.loss_and_grad(&b, 1.0, &mut s).total())
                    / (2.0 * f64::from(h));
                let an = f64::from(g[v][axis]);
                assert!((fd - an).abs() <= 2e-2 * fd.abs().max(1e-3), "{v}/{axis}: {fd} vs {an}");
            }
        }
        // A mesh whose normals are its targets has nothing to match.
        let own = umesh_core::vertex_normals(&m);
        let exact = NormalMatch::new(&m.triangles, own);
        let mut g = vec![Vec3::ZERO; m.vertex_count()];
        assert!(exact.loss_and_grad(&m.positions, 1.0, &mut g).total() < 1e-10);
        assert!(g.iter().all(|x| x.length() < 1e-4));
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
