//! The quantized micro-mesh: base mesh, per-vertex directions and direction
//! bounds, levels, and one UNORM11 value per micro-vertex (docs/conventions.md,
//! NVIDIA's displacement model):
//!
//! ```text
//! p_b = p + n·bias,  d_b = n·scale,  P = lerp(p_b) + lerp(d_b) · value / 2047
//! ```
//!
//! Bounds are fitted per base vertex as the min/max displacement over the
//! micro-vertices of its incident faces; each micro-vertex is re-expressed by
//! projecting its exact position onto its bounded line, clamped to [0, 1]
//! and rounded to 11 bits. The shell between value 0 and 1 is a prismoid per
//! base face; its volume is computed exactly with three tetrahedra.

use crate::{MicroTopology, TriMesh};
use glam::{DVec3, Vec3};

/// Largest UNORM11 value.
pub const UNORM11_MAX: u16 = 2047;

/// The smallest direction-bound scale, in the units of the positions.
pub const MIN_SCALE: f32 = 1e-6;

/// A micro-mesh in NVIDIA's model with quantized values.
#[derive(Clone, Debug, PartialEq)]
pub struct MicroMesh {
    /// Base positions and triangles.
    pub base: TriMesh,
    /// Per base vertex direction (not normalized in general).
    pub directions: Vec<Vec3>,
    /// Per base vertex bias (value 0 sits at `p + n·bias`).
    pub bias: Vec<f32>,
    /// Per base vertex scale (value 1 sits at `p + n·(bias + scale)`).
    pub scale: Vec<f32>,
    /// Levels and micro-vertex numbering.
    pub topology: MicroTopology,
    /// Value per micro-vertex (global id), in units of the bounds: 0 at the
    /// shell bottom, 1 at its top. Values built here are UNORM11 steps
    /// (`k / 2047`); values read from other tools may be anything.
    pub values: Vec<f32>,
}

impl MicroMesh {
    /// Fits bounds to scalar displacements `d` (one per micro-vertex, in the
    /// model `P = lerp(p) + lerp(n)·d`) and quantizes.
    ///
    /// # Panics
    /// When the lengths do not match the topology.
    #[must_use]
    pub fn fit(base: TriMesh, directions: Vec<Vec3>, topology: MicroTopology, d: &[f32]) -> Self {
        let nb = base.vertex_count();
        assert_eq!(directions.len(), nb, "one direction per base vertex");
        assert_eq!(d.len(), topology.vertex_count(), "one displacement per micro-vertex");
        let mut lo = vec![f32::INFINITY; nb];
        let mut hi = vec![f32::NEG_INFINITY; nb];
        for (f, t) in base.triangles.iter().enumerate() {
            let (mut flo, mut fhi) = (f32::INFINITY, f32::NEG_INFINITY);
            for &id in topology.face_vertices(f) {
                flo = flo.min(d[id as usize]);
                fhi = fhi.max(d[id as usize]);
            }
            for &v in t {
                lo[v as usize] = lo[v as usize].min(flo);
                hi[v as usize] = hi[v as usize].max(fhi);
            }
        }
        let bias: Vec<f32> = lo.iter().map(|&l| if l.is_finite() { l } else { 0.0 }).collect();
        let scale: Vec<f32> = lo
            .iter()
            .zip(&hi)
            .map(|(&l, &h)| if l.is_finite() { (h - l).max(MIN_SCALE) } else { 1.0 })
            .collect();
        let mut mesh = Self { base, directions, bias, scale, topology, values: Vec::new() };
        let exact: Vec<Vec3> = (0..mesh.topology.vertex_count() as u32)
            .map(|id| {
                mesh.topology.interpolate(id, &mesh.base.positions)
                    + mesh.topology.interpolate(id, &mesh.directions) * d[id as usize]
            })
            .collect();
        mesh.values = mesh.quantize(&exact);
        mesh
    }

    /// The bottom (`value 0`) and thickness vectors of every base vertex.
    #[must_use]
    pub fn shell_vectors(&self) -> (Vec<Vec3>, Vec<Vec3>) {
        let bottom = self
            .base
            .positions
            .iter()
            .zip(&self.directions)
            .zip(&self.bias)
            .map(|((p, n), b)| *p + *n * *b)
            .collect();
        let thick = self.directions.iter().zip(&self.scale).map(|(n, s)| *n * *s).collect();
        (bottom, thick)
    }

    /// Quantized values of exact micro-vertex positions: the projection onto
    /// each micro-vertex's bounded line, clamped to [0, 1] and rounded to a
    /// UNORM11 step.
    ///
    /// # Panics
    /// When `exact` does not have one position per micro-vertex.
    #[must_use]
    pub fn quantize(&self, exact: &[Vec3]) -> Vec<f32> {
        assert_eq!(exact.len(), self.topology.vertex_count());
        let (bottom, thick) = self.shell_vectors();
        (0..exact.len() as u32)
            .map(|id| {
                let o = self.topology.interpolate(id, &bottom);
                let s = self.topology.interpolate(id, &thick);
                let ss = s.length_squared();
                let t = if ss > 0.0 { (exact[id as usize] - o).dot(s) / ss } else { 0.0 };
                (t.clamp(0.0, 1.0) * f32::from(UNORM11_MAX)).round() / f32::from(UNORM11_MAX)
            })
            .collect()
    }

    /// The dequantized micro-vertex positions.
    #[must_use]
    pub fn positions(&self) -> Vec<Vec3> {
        let (bottom, thick) = self.shell_vectors();
        (0..self.topology.vertex_count() as u32)
            .map(|id| {
                let t = self.values[id as usize];
                self.topology.interpolate(id, &bottom) + self.topology.interpolate(id, &thick) * t
            })
            .collect()
    }

    /// The dequantized micro-mesh as plain triangles.
    #[must_use]
    pub fn tessellate(&self) -> TriMesh {
        TriMesh::new(self.positions(), self.topology.triangles())
    }

    /// Signed volume of each base face's prismoid between values 0 and 1,
    /// split exactly into the tetrahedra `(a0,a1,a2,b2)`, `(a0,a1,b1,b2)`,
    /// `(a0,b0,b1,b2)`; positive when the shell grows along the face normal.
    #[must_use]
    pub fn prismoid_volumes(&self) -> Vec<f64> {
        (0..self.base.face_count()).map(|f| self.prismoid_volume(f)).collect()
    }

    /// The signed volume of base face `f`'s prismoid (see
    /// [`MicroMesh::prismoid_volumes`]).
    ///
    /// # Panics
    /// When `f` is not a base face.
    #[must_use]
    pub fn prismoid_volume(&self, f: usize) -> f64 {
        let tet = |a: DVec3, b: DVec3, c: DVec3, d: DVec3| (b - a).cross(c - a).dot(d - a) / 6.0;
        let t = self.base.triangles[f];
        let corner = |k: usize| {
            let v = t[k] as usize;
            let (p, n) = (self.base.positions[v].as_dvec3(), self.directions[v].as_dvec3());
            let bottom = p + n * f64::from(self.bias[v]);
            (bottom, bottom + n * f64::from(self.scale[v]))
        };
        let [(a0, b0), (a1, b1), (a2, b2)] = [corner(0), corner(1), corner(2)];
        // The middle tetrahedron's vertex order is reversed so that all
        // three are positive for an upright prism.
        tet(a0, a1, a2, b2) + tet(a0, b1, a1, b2) + tet(a0, b0, b1, b2)
    }

    /// Total shell volume `Σ |V_f|` and the number of inverted prismoids
    /// (`V_f < 0`).
    #[must_use]
    pub fn shell_volume(&self) -> (f64, usize) {
        let v = self.prismoid_volumes();
        (v.iter().map(|x| x.abs()).sum(), v.iter().filter(|&&x| x < 0.0).count())
    }

    /// Folds the bounds into positions and directions (`p ← p + n·bias`,
    /// `n ← n·scale`, bias 0, scale 1), what micromesh-tools expects; the
    /// micro-vertex positions do not change.
    pub fn fold_bounds(&mut self) {
        let (bottom, thick) = self.shell_vectors();
        self.base.positions = bottom;
        self.directions = thick;
        self.bias.fill(0.0);
        self.scale.fill(1.0);
    }

    /// The UNORM11 code of every value (`round(t · 2047)`, clamped).
    #[must_use]
    pub fn unorm11(&self) -> Vec<u16> {
        self.values
            .iter()
            .map(|&t| (t.clamp(0.0, 1.0) * f32::from(UNORM11_MAX)).round() as u16)
            .collect()
    }

    /// Whether the bounds are folded (all bias 0 and scale 1).
    #[must_use]
    pub fn is_folded(&self) -> bool {
        self.bias.iter().all(|&b| b == 0.0) && self.scale.iter().all(|&s| s == 1.0)
    }

    /// Narrows each base vertex's bounds to their overlap with `outer`'s and
    /// quantizes the micro-vertices again: a micro-vertex outside `outer`'s
    /// shell moves onto it, the others stay within a quantization step.
    /// The shell becomes no thicker than `outer`'s at any base vertex, and
    /// every prismoid upright in `outer` is upright in the result (where
    /// the overlap would invert one, its corners take `outer`'s bounds).
    /// Returns the number of base vertices whose bounds narrowed, or `None`
    /// (nothing changed) where the two do not share base positions and
    /// directions (bounds along other lines do not compare).
    pub fn narrow_to_shell_of(&mut self, outer: &Self) -> Option<usize> {
        if self.base.positions != outer.base.positions || self.directions != outer.directions {
            return None;
        }
        let exact = self.positions();
        let mut narrowed = 0;
        for v in 0..self.bias.len() {
            let (lo, hi) = (self.bias[v], self.bias[v] + self.scale[v]);
            let (olo, ohi) = (outer.bias[v], outer.bias[v] + outer.scale[v]);
            if lo >= olo && hi <= ohi {
                continue;
            }
            // Where the two do not overlap, the nearest edge of `outer`'s.
            let nlo = lo.max(olo).min(ohi);
            let nhi = hi.min(ohi).max(nlo);
            self.bias[v] = nlo;
            self.scale[v] = (nhi - nlo).max(MIN_SCALE);
            narrowed += 1;
        }
        if narrowed == 0 {
            return Some(0);
        }
        // Bounds mixed from the two can invert a prismoid that neither
        // inverts (with lines far from parallel); its corners then take
        // `outer`'s bounds, until no such prismoid is left (at worst all of
        // `outer`'s, which inverts none of them).
        let outer_volumes = outer.prismoid_volumes();
        loop {
            let mut changed = false;
            for (f, &outer_volume) in outer_volumes.iter().enumerate() {
                if outer_volume < 0.0 || self.prismoid_volume(f) >= 0.0 {
                    continue;
                }
                for &v in &self.base.triangles[f] {
                    let v = v as usize;
                    if (self.bias[v], self.scale[v]) != (outer.bias[v], outer.scale[v]) {
                        (self.bias[v], self.scale[v]) = (outer.bias[v], outer.scale[v]);
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        self.values = self.quantize(&exact);
        Some(narrowed)
    }

    /// Applies the affine map `p ↦ p·k + c` to positions (directions and
    /// bounds scale with `k`: the model is linear), e.g. back to input units.
    pub fn transform(&mut self, k: f32, c: Vec3) {
        for p in &mut self.base.positions {
            *p = *p * k + c;
        }
        for n in &mut self.directions {
            *n *= k;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{sample, vertex_normals};

    fn sphere_micro(level: u8) -> (MicroMesh, Vec<Vec3>) {
        let base = sample::icosphere(2);
        let dirs = vertex_normals(&base);
        let topo = MicroTopology::uniform(&base, level).unwrap();
        // Displace to the unit sphere exactly: d = 1/|lerp n| · (1 − |lerp p|·…) by ray.
        let d: Vec<f32> = (0..topo.vertex_count() as u32)
            .map(|id| {
                let p = topo.interpolate(id, &base.positions);
                let n = topo.interpolate(id, &dirs);
                // Solve |p + n d| = 1 for d (the positive root).
                let (a, b, c) = (n.dot(n), 2.0 * p.dot(n), p.dot(p) - 1.0);
                (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a)
            })
            .collect();
        let exact: Vec<Vec3> = (0..topo.vertex_count() as u32)
            .map(|id| {
                topo.interpolate(id, &base.positions) + topo.interpolate(id, &dirs) * d[id as usize]
            })
            .collect();
        (MicroMesh::fit(base, dirs, topo, &d), exact)
    }

    #[test]
    fn dequantized_positions_are_within_half_a_step() {
        let (m, exact) = sphere_micro(3);
        let (_, thick) = m.shell_vectors();
        for (id, (q, e)) in m.positions().iter().zip(&exact).enumerate() {
            let s = m.topology.interpolate(id as u32, &thick).length();
            // Half a quantization step along the line, plus the projection
            // residual of the non-parallel line (small for smooth bounds).
            assert!(q.distance(*e) <= 0.5 * s / 2047.0 + 2e-3, "{id}: {}", q.distance(*e));
        }
        assert!(m.positions().iter().all(|p| (p.length() - 1.0).abs() < 3e-3));
    }

    #[test]
    fn shell_volume_is_positive_and_folding_keeps_positions() {
        let (mut m, _) = sphere_micro(2);
        let (v, inverted) = m.shell_volume();
        assert!(v > 0.0 && inverted == 0, "{v} {inverted}");
        let before = m.positions();
        m.fold_bounds();
        assert!(m.is_folded());
        for (a, b) in m.positions().iter().zip(&before) {
            assert!(a.distance(*b) < 1e-5);
        }
        let (v2, _) = m.shell_volume();
        assert!((v - v2).abs() < 1e-6 * v.max(1.0));
    }

    #[test]
    fn narrowing_keeps_the_shell_within_the_outer_one() {
        let (m, _) = sphere_micro(2);
        // The same lines, displaced ±2 % around the sphere: a thicker shell.
        let positions = m.positions();
        let d: Vec<f32> = (0..m.topology.vertex_count())
            .map(|id| {
                let p = positions[id];
                let n = m.topology.interpolate(id as u32, &m.directions);
                let wobble = if id % 2 == 0 { 0.02 } else { -0.02 };
                (p - m.topology.interpolate(id as u32, &m.base.positions)).dot(n)
                    / n.length_squared()
                    + wobble
            })
            .collect();
        let thick = MicroMesh::fit(m.base.clone(), m.directions.clone(), m.topology.clone(), &d);
        assert!(thick.shell_volume().0 > m.shell_volume().0);

        let mut narrowed = thick.clone();
        let count = narrowed.narrow_to_shell_of(&m).unwrap();
        assert!(count > 0);
        for v in 0..m.bias.len() {
            let eps = 1e-6 * (1.0 + m.bias[v].abs() + m.scale[v]);
            assert!(narrowed.bias[v] >= m.bias[v] - eps, "{v}");
            assert!(narrowed.bias[v] + narrowed.scale[v] <= m.bias[v] + m.scale[v] + eps, "{v}");
        }
        assert!(narrowed.shell_volume().0 <= m.shell_volume().0 * (1.0 + 1e-6));
        // Every micro-vertex moved by at most the wobble (onto the shell).
        for (a, b) in narrowed.positions().iter().zip(thick.positions()) {
            assert!(a.distance(b) <= 0.021 * 1.5, "{}", a.distance(b));
        }

        // A shell inside the outer one is kept as it is.
        let mut same = m.clone();
        assert_eq!(same.narrow_to_shell_of(&thick), Some(0));
        assert_eq!(same, m);
        assert_eq!(same.narrow_to_shell_of(&m), Some(0));
        // Other lines do not compare.
        let mut other = thick.clone();
        other.directions[0] *= 2.0;
        let before = other.clone();
        assert_eq!(other.narrow_to_shell_of(&m), None);
        assert_eq!(other, before);
    }

    #[test]
    fn narrowing_inverts_no_prismoid() {
        // Lines far from parallel, where the overlap of two upright shells'
        // bounds is an inverted prismoid (found by a search).
        let base = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let directions =
            vec![Vec3::new(-1.0, 0.0, 1.0), Vec3::new(-0.75, 0.25, 1.0), Vec3::new(0.75, 0.5, 1.0)];
        let topology = MicroTopology::uniform(&base, 0).unwrap();
        let with = |bias: [f32; 3], top: [f32; 3]| MicroMesh {
            base: base.clone(),
            directions: directions.clone(),
            bias: bias.to_vec(),
            scale: (0..3).map(|k| top[k] - bias[k]).collect(),
            topology: topology.clone(),
            values: vec![0.5; 3],
        };
        let mut m = with([-0.75, -1.0, 0.0], [0.5, 0.75, 1.0]);
        let outer = with([-0.75, 0.5, 0.0], [-0.25, 1.0, 0.75]);
        assert!(m.prismoid_volume(0) > 0.0 && outer.prismoid_volume(0) > 0.0);
        // The plain overlap of the two is inverted.
        let overlap = with([-0.75, 0.5, 0.0], [-0.25, 0.75, 0.75]);
        assert!(overlap.prismoid_volume(0) < 0.0);
        assert_eq!(m.narrow_to_shell_of(&outer), Some(3));
        assert!(m.prismoid_volume(0) >= 0.0, "{}", m.prismoid_volume(0));
        assert!(m.shell_volume().0 <= outer.shell_volume().0 * (1.0 + 1e-6));
    }

    #[test]
    fn prismoid_of_a_unit_prism_is_exact() {
        // One triangle of area 1/2 extruded by 2 along +z: volume 1.
        let base = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        let topo = MicroTopology::uniform(&base, 0).unwrap();
        let m = MicroMesh {
            base,
            directions: vec![Vec3::Z; 3],
            bias: vec![0.0; 3],
            scale: vec![2.0; 3],
            topology: topo,
            values: vec![0.0; 3],
        };
        assert!((m.prismoid_volumes()[0] - 1.0).abs() < 1e-12);
    }
}
