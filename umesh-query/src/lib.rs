//! umesh-query: spatial queries against a triangle mesh through a BVH
//! (obvhs' BVH2, built once): the nearest hit of a line along ±direction
//! within a bound, and the closest point of the surface to a point, each
//! with the id of the face it lies on.
//!
//! It is its own crate because three consumers need it and must not depend
//! on each other: staged baking (umesh-bake) casts micro-vertices onto the
//! original, evaluation (umesh-eval) measures the distance of every input
//! vertex to a micro-mesh, and the Chamfer level-of-detail criterion
//! (umesh-lod) measures distances both ways. The geometry error that
//! evaluation reports ([`geometry_error`]) is defined here too, so that the
//! differentiable build's held-out selection measures its candidates the
//! same way.
//!
//! Queries take `&self` and are meant to run concurrently; the closest-point
//! traversal keeps its stack in a caller-owned [`Scratch`], so a loop over
//! millions of points allocates nothing after its first query per thread.
//!
//! # Example
//!
//! ```
//! use umesh_core::{glam::Vec3, sample::icosphere};
//! use umesh_query::{Scratch, Surface};
//!
//! let sphere = Surface::new(&icosphere(8));
//! let hit = sphere.nearest_along(Vec3::ZERO, Vec3::X, 2.0).unwrap();
//! assert!((hit.s - 1.0).abs() < 0.02);
//! let mut scratch = Scratch::default();
//! let c = sphere.closest_point(Vec3::new(0.0, 3.0, 0.0), &mut scratch).unwrap();
//! assert!((c.distance_squared.sqrt() - 2.0).abs() < 0.02);
//! assert!((c.face as usize) < icosphere(8).face_count());
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod error;

pub use error::{GeometryError, geometry_error, voronoi_areas};

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::bvh2::Bvh2;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use umesh_core::TriMesh;

/// A hit of a line `origin + s·dir`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineHit {
    /// The signed line parameter (in units of `dir`).
    pub s: f32,
    /// The face hit (index into the mesh's triangles).
    pub face: u32,
}

/// The closest point of the surface to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestPoint {
    /// The point on the surface.
    pub point: Vec3,
    /// Its squared distance to the query point.
    pub distance_squared: f32,
    /// The face it lies on (index into the mesh's triangles).
    pub face: u32,
}

/// Which faces a line query may hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Facing {
    /// Every face, from either side.
    Any,
    /// Only faces whose normal (counter-clockwise winding) points along the
    /// query direction, `n·dir ≥ 0`, whichever way along the line the hit
    /// lies: the side of the surface that a micro-vertex displaced along an
    /// outward direction belongs to, not the back of a thin part beside it.
    Along,
}

/// Traversal state of [`Surface::closest_point`], owned by the caller and
/// reused across queries (one per thread).
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    stack: Vec<(u32, f32)>,
}

/// A triangle mesh with a BVH over its triangles.
pub struct Surface {
    bvh: Bvh2,
    /// Corner positions in BVH primitive order.
    corners: Vec<[Vec3; 3]>,
    /// The mesh face of every BVH primitive.
    faces: Vec<u32>,
    /// The group of every BVH primitive (empty: no groups).
    groups: Vec<u32>,
    /// Per BVH node, bit `g % 64` set for every group `g` of a primitive
    /// under it (empty: no groups): a grouped closest-point query passes by
    /// the subtrees that hold none of its group.
    masks: Vec<u64>,
}

/// A group's bit in [`Surface`]'s node masks.
fn group_bit(g: u32) -> u64 {
    1 << (g % 64)
}

impl Surface {
    /// Builds the BVH of `mesh`. Triangles with an index out of range, a
    /// non-finite corner, or an extent that overflows `f32` are left out (no
    /// query can hit them, and obvhs' builder does not terminate on infinite
    /// boxes).
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertex_count();
        let (faces, corners): (Vec<u32>, Vec<[Vec3; 3]>) = mesh
            .triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| t.iter().all(|&i| (i as usize) < n))
            .map(|(f, t)| (f as u32, t.map(|i| mesh.positions[i as usize])))
            .filter(|(_, c)| {
                let lo = c[0].min(c[1]).min(c[2]);
                let hi = c[0].max(c[1]).max(c[2]);
                c.iter().all(|p| p.is_finite()) && (hi - lo).is_finite() && (hi + lo).is_finite()
            })
            .unzip();
        let tris: Vec<RtTriangle> = corners
            .iter()
            .map(|c| RtTriangle::new(c[0].into(), c[1].into(), c[2].into()))
            .collect();
        let mut time = std::time::Duration::ZERO;
        let bvh = obvhs::bvh2::builder::build_bvh2(&tris, BvhBuildParams::fast_build(), &mut time);
        // Reorder primitives into BVH order so leaves index them directly.
        let order = &bvh.primitive_indices;
        let corners = order.iter().map(|&i| corners[i as usize]).collect();
        let faces = order.iter().map(|&i| faces[i as usize]).collect();
        Self { bvh, corners, faces, groups: Vec::new(), masks: Vec::new() }
    }

    /// [`new`](Self::new), with a group id per face of `mesh` (its
    /// connected component, say) that queries can be restricted to.
    ///
    /// # Panics
    /// When `groups` does not have one entry per face.
    #[must_use]
    pub fn with_groups(mesh: &TriMesh, groups: &[u32]) -> Self {
        assert_eq!(groups.len(), mesh.face_count(), "one group per face");
        let mut s = Self::new(mesh);
        s.groups = s.faces.iter().map(|&f| groups[f as usize]).collect();
        s.masks = node_masks(&s.bvh.nodes, &s.groups);
        s
    }

    /// Whether BVH primitive `k` may be hit by a query restricted to
    /// `group`.
    fn in_group(&self, k: usize, group: Option<u32>) -> bool {
        match (group, self.groups.get(k)) {
            (Some(g), Some(&h)) => g == h,
            _ => true,
        }
    }

    /// Triangles in the BVH.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.corners.len()
    }

    /// Nearest intersection of the line `origin + s·dir`, `|s| ≤ max_s`
    /// (both directions). Ties between `+s` and `−s` go to `+s`.
    #[must_use]
    pub fn nearest_along(&self, origin: Vec3, dir: Vec3, max_s: f32) -> Option<LineHit> {
        self.nearest_along_with(origin, dir, max_s, Facing::Any, None)
    }

    /// [`nearest_along`](Self::nearest_along), keeping only the faces that
    /// `facing` accepts and, with `Some(group)` on a surface built
    /// [`with_groups`](Self::with_groups), that are in `group`.
    #[must_use]
    pub fn nearest_along_with(
        &self,
        origin: Vec3,
        dir: Vec3,
        max_s: f32,
        facing: Facing,
        group: Option<u32>,
    ) -> Option<LineHit> {
        if self.corners.is_empty()
            || max_s.is_nan()
            || max_s <= 0.0
            || dir == Vec3::ZERO
            || !origin.is_finite()
            || !dir.is_finite()
        {
            return None;
        }
        let mut best: Option<LineHit> = None;
        for sign in [1.0f32, -1.0] {
            let limit = best.map_or(max_s, |b| b.s.abs());
            let ray = Ray::new(Vec3A::from(origin), Vec3A::from(dir * sign), 0.0, limit);
            let mut hit = RayHit::none();
            // Möller–Trumbore's determinant is −(ray direction)·(e1 × e2):
            // with the ray along −dir its sign flips.
            let keep = match facing {
                Facing::Any => 0.0,
                Facing::Along => -sign,
            };
            let test = |r: &Ray, id: usize| {
                if self.in_group(id, group) {
                    intersect(&self.corners[id], r, keep)
                } else {
                    f32::INFINITY
                }
            };
            if self.bvh.ray_traverse(ray, &mut hit, test) && hit.t <= limit {
                best =
                    Some(LineHit { s: sign * hit.t, face: self.faces[hit.primitive_id as usize] });
            }
        }
        best
    }

    /// The closest point of the surface to `p`; `None` for an empty
    /// surface or a non-finite `p`.
    #[must_use]
    pub fn closest_point(&self, p: Vec3, scratch: &mut Scratch) -> Option<ClosestPoint> {
        self.closest_point_in(p, scratch, None)
    }

    /// [`closest_point`](Self::closest_point) among the faces of `group`
    /// (all faces with `None`, or on a surface without groups); `None` also
    /// when the group has no face.
    #[must_use]
    pub fn closest_point_in(
        &self,
        p: Vec3,
        scratch: &mut Scratch,
        group: Option<u32>,
    ) -> Option<ClosestPoint> {
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() || self.corners.is_empty() || !p.is_finite() {
            return None;
        }
        let pa = Vec3A::from(p);
        let box_dist = |i: usize| {
            let n = &nodes[i];
            let d = (n.aabb.min - pa).max(pa - n.aabb.max).max(Vec3A::ZERO);
            d.length_squared()
        };
        // A subtree without a primitive of `group` cannot change the
        // result: passing it by visits the others in the same order, with
        // the same pruning, so the answer is the same, bit for bit.
        let bit = match group {
            Some(g) if !self.masks.is_empty() => group_bit(g),
            _ => u64::MAX,
        };
        let holds = |i: u32| self.masks.get(i as usize).is_none_or(|&m| m & bit != 0);
        if !holds(0) {
            return None;
        }
        let mut best = (Vec3::ZERO, f32::INFINITY, 0usize);
        let stack = &mut scratch.stack;
        stack.clear();
        stack.push((0, box_dist(0)));
        while let Some((i, d)) = stack.pop() {
            if d >= best.1 {
                continue;
            }
            let n = &nodes[i as usize];
            if n.prim_count > 0 {
                for k in n.first_index..n.first_index + n.prim_count {
                    if !self.in_group(k as usize, group) {
                        continue;
                    }
                    let [a, b, c] = self.corners[k as usize];
                    let q = closest_on_triangle(p, a, b, c);
                    let dq = q.distance_squared(p);
                    if dq < best.1 {
                        best = (q, dq, k as usize);
                    }
                }
            } else {
                let (l, r) = (n.first_index, n.first_index + 1);
                let (dl, dr) = (box_dist(l as usize), box_dist(r as usize));
                // Visit the nearer child first (pushed last).
                let order = if dl < dr { [(r, dr), (l, dl)] } else { [(l, dl), (r, dr)] };
                for (c, dc) in order {
                    if holds(c) {
                        stack.push((c, dc));
                    }
                }
            }
        }
        best.1.is_finite().then(|| ClosestPoint {
            point: best.0,
            distance_squared: best.1,
            face: self.faces[best.2],
        })
    }
}

/// Per node of `nodes`, the OR of [`group_bit`] over the groups of the
/// primitives under it (`groups` in BVH primitive order).
fn node_masks(nodes: &[obvhs::bvh2::node::Bvh2Node], groups: &[u32]) -> Vec<u64> {
    let mut masks = vec![0u64; nodes.len()];
    if nodes.is_empty() {
        return masks;
    }
    // Pre-order from the root, then children before parents.
    let mut order = Vec::with_capacity(nodes.len());
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        order.push(i);
        let n = &nodes[i as usize];
        if n.prim_count == 0 {
            stack.extend([n.first_index, n.first_index + 1]);
        }
    }
    for &i in order.iter().rev() {
        let n = &nodes[i as usize];
        masks[i as usize] = if n.prim_count > 0 {
            let prims = n.first_index as usize..(n.first_index + n.prim_count) as usize;
            groups[prims].iter().fold(0, |m, &g| m | group_bit(g))
        } else {
            masks[n.first_index as usize] | masks[n.first_index as usize + 1]
        };
    }
    masks
}

/// Two-sided Möller–Trumbore intersection with a small tolerance on the
/// barycentric tests, so that a line through an edge or vertex of a closed
/// mesh is not missed by both triangles (obvhs' `RtTriangle::intersect`
/// rejects `−0.0` weights and so misses exact edge hits).
///
/// `keep_sign` non-zero keeps only triangles whose determinant has its sign
/// (the determinant is `−d·(e1 × e2)`).
fn intersect(t: &[Vec3; 3], ray: &Ray, keep_sign: f32) -> f32 {
    const EPS: f32 = 1e-6;
    let (o, d) = (Vec3::from(ray.origin), Vec3::from(ray.direction));
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 || !det.is_finite() || det * keep_sign < 0.0 {
        return f32::INFINITY;
    }
    let inv = 1.0 / det;
    let tv = o - t[0];
    let u = tv.dot(pv) * inv;
    if !(-EPS..=1.0 + EPS).contains(&u) {
        return f32::INFINITY;
    }
    let qv = tv.cross(e1);
    let v = d.dot(qv) * inv;
    if v < -EPS || u + v > 1.0 + EPS {
        return f32::INFINITY;
    }
    let s = e2.dot(qv) * inv;
    if s >= ray.tmin && s <= ray.tmax { s } else { f32::INFINITY }
}

/// The point of triangle `abc` closest to `p` (Ericson, *Real-Time Collision
/// Detection*, §5.1.5), by Voronoi regions.
#[must_use]
pub fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::sample::icosphere;

    #[test]
    fn rays_and_closest_points_on_a_sphere() {
        let m = icosphere(16);
        let s = Surface::new(&m);
        let mut scratch = Scratch::default();
        // From the centre along +x, the sphere is hit at about 1.
        let t = s.nearest_along(Vec3::ZERO, Vec3::X, 2.0).unwrap();
        assert!((t.s.abs() - 1.0).abs() < 1e-2, "{t:?}");
        // From outside, the nearest hit is backwards along −x.
        let t = s.nearest_along(Vec3::new(1.2, 0.0, 0.0), Vec3::X, 1.0).unwrap();
        assert!((t.s + 0.2).abs() < 1e-2, "{t:?}");
        // The face id is the face the hit point lies on.
        let [a, b, c] = m.triangles[t.face as usize].map(|i| m.positions[i as usize]);
        let p = Vec3::new(1.2 + t.s, 0.0, 0.0);
        assert!(closest_on_triangle(p, a, b, c).distance(p) < 1e-5);
        assert!(s.nearest_along(Vec3::new(3.0, 0.0, 0.0), Vec3::Y, 1.0).is_none());
        let c = s.closest_point(Vec3::new(0.0, 2.0, 0.0), &mut scratch).unwrap();
        assert!((c.point.length() - 1.0).abs() < 1e-2);
        assert!((c.distance_squared.sqrt() - 1.0).abs() < 1e-2);
        // Brute force agrees, on the distance and on the face.
        for p in [Vec3::new(0.3, -0.2, 0.1), Vec3::new(1.5, 0.7, -0.4)] {
            let (face, brute) = m
                .triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| m.positions[i as usize]);
                    closest_on_triangle(p, a, b, c).distance_squared(p)
                })
                .enumerate()
                .fold((0, f32::INFINITY), |b, (f, d)| if d < b.1 { (f, d) } else { b });
            let c = s.closest_point(p, &mut scratch).unwrap();
            assert!((c.distance_squared - brute).abs() < 1e-6);
            let [a0, b0, c0] = m.triangles[c.face as usize].map(|i| m.positions[i as usize]);
            let on_face = closest_on_triangle(p, a0, b0, c0).distance_squared(p);
            assert!((on_face - brute).abs() < 1e-6, "face {} vs {face}", c.face);
        }
    }

    #[test]
    fn facing_along_skips_the_back_of_a_thin_part() {
        // A thin closed slab, the unit cube flattened to 0 ≤ z ≤ 0.02 with
        // outward normals. From just above the bottom, along +z: the
        // nearest hit is the bottom (behind, 0.001 away), which faces −z;
        // the top (0.019 ahead) faces +z.
        let mut slab = umesh_core::zoo::cube();
        for p in &mut slab.positions {
            p.z *= 0.02;
        }
        let s = Surface::new(&slab);
        let p = Vec3::new(0.3, 0.4, 0.001);
        let any = s.nearest_along(p, Vec3::Z, 1.0).unwrap();
        assert!((any.s + 0.001).abs() < 1e-6, "{any:?}");
        let along = s.nearest_along_with(p, Vec3::Z, 1.0, Facing::Along, None).unwrap();
        assert!((along.s - 0.019).abs() < 1e-6, "{along:?}");
        let down = s.nearest_along_with(p, -Vec3::Z, 1.0, Facing::Along, None).unwrap();
        assert!((down.s - 0.001).abs() < 1e-6, "{down:?}");
        // Along +x the side x = 0 (0.3 behind) faces −x; x = 1 is too far.
        assert!(s.nearest_along(p, Vec3::X, 0.5).is_some());
        assert!(s.nearest_along_with(p, Vec3::X, 0.5, Facing::Along, None).is_none());
    }

    #[test]
    fn queries_stay_in_their_group() {
        // Two concentric spheres, radius 1 (group 0) and 2 (group 1).
        let mut m = icosphere(8);
        let n = m.vertex_count() as u32;
        let outer = icosphere(8);
        m.positions.extend(outer.positions.iter().map(|p| *p * 2.0));
        m.triangles.extend(outer.triangles.iter().map(|t| t.map(|i| i + n)));
        let groups: Vec<u32> =
            (0..m.face_count()).map(|f| u32::from(f >= outer.face_count())).collect();
        let s = Surface::with_groups(&m, &groups);
        let o = Vec3::new(0.0, 0.0, 1.4);
        let near = |g| s.nearest_along_with(o, Vec3::Z, 1.0, Facing::Any, g).unwrap().s;
        assert!((near(None) + 0.4).abs() < 0.02 && (near(Some(0)) + 0.4).abs() < 0.02);
        assert!((near(Some(1)) - 0.6).abs() < 0.02);
        let mut scratch = Scratch::default();
        let far = Vec3::new(0.0, 3.0, 0.0);
        let c = s.closest_point_in(far, &mut scratch, Some(0)).unwrap();
        assert!((c.point.length() - 1.0).abs() < 0.02 && groups[c.face as usize] == 0);
        let c = s.closest_point(far, &mut scratch).unwrap();
        assert!((c.point.length() - 2.0).abs() < 0.02 && groups[c.face as usize] == 1);
        assert!(s.closest_point_in(far, &mut scratch, Some(7)).is_none());
    }

    proptest::proptest! {
        /// The node masks only pass by subtrees without a primitive of the
        /// query's group: the same answers, bit for bit, as the traversal
        /// without them, on soups of many groups (more than 64, so that
        /// groups share bits) and for groups that have no face.
        #[test]
        fn group_masks_change_no_answer(
            corners in proptest::collection::vec(
                proptest::array::uniform9(-1.0f32..1.0), 1..300),
            labels in proptest::collection::vec(0u32..150, 300),
            points in proptest::collection::vec(proptest::array::uniform3(-1.5f32..1.5), 1..40),
            asked in proptest::collection::vec(0u32..200, 40),
        ) {
            let positions: Vec<Vec3> = corners
                .iter()
                .flat_map(|c| [0, 3, 6].map(|k| Vec3::new(c[k], c[k + 1] * 0.1 + c[k] * 0.3, c[k + 2])))
                .collect();
            let triangles: Vec<[u32; 3]> =
                (0..corners.len() as u32).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
            let mesh = TriMesh::new(positions, triangles);
            let groups = &labels[..mesh.face_count()];
            let masked = Surface::with_groups(&mesh, groups);
            let mut plain = Surface::with_groups(&mesh, groups);
            plain.masks.clear();
            let mut scratch = Scratch::default();
            for (p, &g) in points.iter().zip(&asked) {
                let p = Vec3::from_array(*p);
                for group in [Some(g), Some(groups[g as usize % groups.len()]), None] {
                    let a = masked.closest_point_in(p, &mut scratch, group);
                    let b = plain.closest_point_in(p, &mut scratch, group);
                    proptest::prop_assert_eq!(a, b);
                }
            }
        }
    }

    #[test]
    fn non_finite_and_overflowing_triangles_are_left_out() {
        let big = 3e38f32;
        let m = TriMesh::new(
            vec![
                Vec3::ZERO,
                Vec3::X,
                Vec3::Y,
                Vec3::new(-big, 0.0, 0.0),
                Vec3::new(big, 0.0, 0.0),
                Vec3::new(0.0, f32::NAN, 0.0),
            ],
            vec![[0, 1, 2], [3, 4, 0], [0, 1, 5], [0, 1, 9]],
        );
        let s = Surface::new(&m);
        assert_eq!(s.triangle_count(), 1);
        let mut scratch = Scratch::default();
        assert_eq!(s.closest_point(Vec3::new(0.2, 0.2, 1.0), &mut scratch).unwrap().face, 0);
        assert!(s.closest_point(Vec3::NAN, &mut scratch).is_none());
        assert!(s.nearest_along(Vec3::NAN, Vec3::Z, 1.0).is_none());
    }
}
