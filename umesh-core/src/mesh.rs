//! The triangle mesh: plain positions and index triples.
//!
//! Everything derived from a mesh (edges, neighbours, normals) is computed
//! explicitly by the caller from this value; nothing is cached inside it.

use glam::{DVec3, Vec3};

/// A triangle mesh: `f32` positions and counter-clockwise `u32` triangles.
///
/// The mesh may be invalid (out-of-range indices, NaNs, non-manifold
/// edges): [`crate::validate()`] says how, [`crate::cleanup()`] repairs what
/// can be repaired.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Triangles as vertex index triples, corners (W, U, V) = (v0, v1, v2).
    pub triangles: Vec<[u32; 3]>,
}

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: Vec3,
    /// Largest corner.
    pub max: Vec3,
}

impl Aabb {
    /// The length of the box diagonal, in `f64`.
    #[must_use]
    pub fn diagonal(&self) -> f64 {
        (self.max.as_dvec3() - self.min.as_dvec3()).length()
    }

    /// The box centre, in `f64`.
    #[must_use]
    pub fn center(&self) -> DVec3 {
        (self.max.as_dvec3() + self.min.as_dvec3()) * 0.5
    }
}

impl TriMesh {
    /// A mesh from positions and triangles.
    #[must_use]
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Self {
        Self { positions, triangles }
    }

    /// Number of triangles.
    #[must_use]
    pub fn face_count(&self) -> usize {
        self.triangles.len()
    }

    /// Number of stored vertices (referenced or not).
    #[must_use]
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// The three corner positions of face `f`, in `f64`.
    ///
    /// # Panics
    /// When `f` or one of its indices is out of range.
    #[must_use]
    pub fn corners(&self, f: usize) -> [DVec3; 3] {
        let [a, b, c] = self.triangles[f];
        [
            self.positions[a as usize].as_dvec3(),
            self.positions[b as usize].as_dvec3(),
            self.positions[c as usize].as_dvec3(),
        ]
    }

    /// `(p1 − p0) × (p2 − p0)` of face `f` in `f64`: twice the area times the
    /// unit normal.
    #[must_use]
    pub fn face_cross(&self, f: usize) -> DVec3 {
        let [p0, p1, p2] = self.corners(f);
        (p1 - p0).cross(p2 - p0)
    }

    /// The area of face `f`.
    #[must_use]
    pub fn face_area(&self, f: usize) -> f64 {
        0.5 * self.face_cross(f).length()
    }

    /// Bounding box of the vertices that triangles reference, ignoring
    /// non-finite coordinates; `None` when there is no such vertex.
    #[must_use]
    pub fn bounding_box(&self) -> Option<Aabb> {
        let mut used = vec![false; self.positions.len()];
        for t in &self.triangles {
            for &i in t {
                if let Some(u) = used.get_mut(i as usize) {
                    *u = true;
                }
            }
        }
        let mut bb: Option<Aabb> = None;
        for (p, _) in self.positions.iter().zip(&used).filter(|(p, u)| **u && p.is_finite()) {
            bb = Some(match bb {
                None => Aabb { min: *p, max: *p },
                Some(b) => Aabb { min: b.min.min(*p), max: b.max.max(*p) },
            });
        }
        bb
    }

    /// Signed volume enclosed by the triangles (positive when a closed mesh
    /// is oriented outward), by the divergence theorem in `f64`.
    #[must_use]
    pub fn signed_volume(&self) -> f64 {
        (0..self.triangles.len())
            .map(|f| {
                let [a, b, c] = self.corners(f);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Reverses the orientation of every triangle.
    pub fn flip(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::zoo;

    #[test]
    fn cube_volume_and_box() {
        let cube = zoo::cube();
        assert!((cube.signed_volume() - 1.0).abs() < 1e-12);
        let bb = cube.bounding_box().unwrap();
        assert!((bb.diagonal() - 3f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn box_ignores_unreferenced_and_nan() {
        let mut m = zoo::tetrahedron();
        m.positions.push(glam::Vec3::splat(100.0));
        let bb = m.bounding_box().unwrap();
        assert!(bb.max.x <= 1.0);
    }
}
