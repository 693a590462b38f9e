//! Normalization to unit scale: the mesh is moved so that its bounding box is
//! centred at the origin and scaled so that the box diagonal is 1 (every
//! point then lies within distance 1/2 of the origin). The transform is kept
//! so that outputs can be written back in the input's units.

use crate::{MicroMesh, TriMesh};
use glam::{DVec3, Vec3};

/// `normalized = (original − center) · scale`, and its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalization {
    /// Centre of the original bounding box.
    pub center: DVec3,
    /// Reciprocal of the original bounding-box diagonal.
    pub scale: f64,
}

impl Normalization {
    /// The identity transform.
    pub const IDENTITY: Self = Self { center: DVec3::ZERO, scale: 1.0 };

    /// The transform that normalizes `mesh`; `None` when the mesh has no
    /// finite referenced vertex or its bounding box is a single point.
    #[must_use]
    pub fn fit(mesh: &TriMesh) -> Option<Self> {
        let bb = mesh.bounding_box()?;
        let diag = bb.diagonal();
        (diag > 0.0 && diag.is_finite()).then(|| Self { center: bb.center(), scale: 1.0 / diag })
    }

    /// Maps a point of the original into normalized space.
    #[must_use]
    pub fn to_normalized(&self, p: Vec3) -> Vec3 {
        ((p.as_dvec3() - self.center) * self.scale).as_vec3()
    }

    /// Maps a normalized point back to the original's units.
    #[must_use]
    pub fn to_original(&self, p: Vec3) -> Vec3 {
        (p.as_dvec3() / self.scale + self.center).as_vec3()
    }

    /// Maps a length of normalized space to the original's units.
    #[must_use]
    pub fn length_to_original(&self, d: f64) -> f64 {
        d / self.scale
    }

    /// Normalizes every position of `mesh` in place.
    pub fn apply(&self, mesh: &mut TriMesh) {
        for p in &mut mesh.positions {
            *p = self.to_normalized(*p);
        }
    }

    /// Undoes [`Normalization::apply`] in place.
    pub fn invert(&self, mesh: &mut TriMesh) {
        for p in &mut mesh.positions {
            *p = self.to_original(*p);
        }
    }

    /// Normalizes a micro-mesh given in the original's units: base
    /// positions as points, directions as vectors (the model
    /// `p + n·(bias + scale·value)` is linear in `(p, n)`, so bounds and
    /// values are unchanged). Computed in `f64`.
    pub fn apply_micro(&self, micro: &mut MicroMesh) {
        self.apply(&mut micro.base);
        for n in &mut micro.directions {
            *n = (n.as_dvec3() * self.scale).as_vec3();
        }
    }

    /// Undoes [`Normalization::apply_micro`]: back to the original's units.
    pub fn invert_micro(&self, micro: &mut MicroMesh) {
        self.invert(&mut micro.base);
        for n in &mut micro.directions {
            *n = (n.as_dvec3() / self.scale).as_vec3();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zoo;

    #[test]
    fn micro_meshes_round_trip_through_the_normalization() {
        let base = crate::sample::icosphere(2);
        let dirs = crate::vertex_normals(&base);
        let topo = crate::MicroTopology::uniform(&base, 1).unwrap();
        let d: Vec<f32> = (0..topo.vertex_count()).map(|i| 0.01 * (i % 5) as f32).collect();
        let mut m = MicroMesh::fit(base, dirs, topo, &d);
        let unit = Normalization { center: DVec3::new(3.0, -1.0, 2.0), scale: 0.25 };
        let before = m.positions();
        unit.invert_micro(&mut m);
        for (a, b) in before.iter().zip(m.positions()) {
            assert!(unit.to_normalized(b).distance(*a) < 1e-5);
        }
        unit.apply_micro(&mut m);
        for (a, b) in before.iter().zip(m.positions()) {
            assert!(a.distance(b) < 1e-5);
        }
    }

    #[test]
    fn normalized_zoo_has_unit_diagonal_and_round_trips() {
        for (name, mesh) in zoo::all() {
            let Some(n) = Normalization::fit(&mesh) else { panic!("{name}") };
            let mut m = mesh.clone();
            n.apply(&mut m);
            let bb = m.bounding_box().unwrap();
            assert!((bb.diagonal() - 1.0).abs() < 1e-6, "{name}");
            assert!(bb.center().length() < 1e-6, "{name}");
            n.invert(&mut m);
            for (a, b) in m.positions.iter().zip(&mesh.positions) {
                assert!(a.distance(*b) < 1e-5, "{name}");
            }
        }
    }

    #[test]
    fn a_point_cannot_be_normalized() {
        let m = TriMesh::new(vec![Vec3::ONE; 3], vec![[0, 1, 2]]);
        assert_eq!(Normalization::fit(&m), None);
        assert_eq!(Normalization::fit(&TriMesh::default()), None);
    }
}
