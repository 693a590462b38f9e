//! Queries against the original surface through a BVH (obvhs, built once):
//! the nearest hit of a line along ±direction within a bound, and the
//! closest point (for baking fallbacks and the geometry-error metric).

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::bvh2::Bvh2;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use umesh_core::TriMesh;

/// The original mesh with a BVH over its triangles.
pub struct Surface {
    bvh: Bvh2,
    /// Corner positions in BVH primitive order (for closest points).
    corners: Vec<[Vec3; 3]>,
}

impl Surface {
    /// Builds the BVH of `mesh` (triangles with an index out of range or a
    /// non-finite corner are left out).
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertex_count();
        let corners: Vec<[Vec3; 3]> = mesh
            .triangles
            .iter()
            .filter(|t| t.iter().all(|&i| (i as usize) < n))
            .map(|t| t.map(|i| mesh.positions[i as usize]))
            .filter(|c| c.iter().all(|p| p.is_finite()))
            .collect();
        let tris: Vec<RtTriangle> = corners
            .iter()
            .map(|c| RtTriangle::new(c[0].into(), c[1].into(), c[2].into()))
            .collect();
        let mut time = std::time::Duration::ZERO;
        let bvh = obvhs::bvh2::builder::build_bvh2(&tris, BvhBuildParams::fast_build(), &mut time);
        // Reorder primitives into BVH order so leaves index them directly.
        let corners = bvh.primitive_indices.iter().map(|&i| corners[i as usize]).collect();
        Self { bvh, corners }
    }

    /// Nearest intersection of the line `origin + s·dir`, `|s| ≤ max_s`
    /// (both directions), as the signed parameter `s`.
    #[must_use]
    pub fn nearest_along(&self, origin: Vec3, dir: Vec3, max_s: f32) -> Option<f32> {
        if self.corners.is_empty() || max_s.is_nan() || max_s <= 0.0 || dir == Vec3::ZERO {
            return None;
        }
        let mut best: Option<f32> = None;
        for sign in [1.0f32, -1.0] {
            let limit = best.map_or(max_s, |b| b.abs());
            let ray = Ray::new(Vec3A::from(origin), Vec3A::from(dir * sign), 0.0, limit);
            let mut hit = RayHit::none();
            if self.bvh.ray_traverse(ray, &mut hit, |r, id| intersect(&self.corners[id], r))
                && hit.t <= limit
            {
                best = Some(sign * hit.t);
            }
        }
        best
    }

    /// The closest point of the surface to `p` and its squared distance.
    #[must_use]
    pub fn closest_point(&self, p: Vec3) -> Option<(Vec3, f32)> {
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() || self.corners.is_empty() {
            return None;
        }
        let pa = Vec3A::from(p);
        let box_dist = |i: usize| {
            let n = &nodes[i];
            let d = (n.aabb.min - pa).max(pa - n.aabb.max).max(Vec3A::ZERO);
            d.length_squared()
        };
        let mut best = (Vec3::ZERO, f32::INFINITY);
        let mut stack = vec![(0usize, box_dist(0))];
        while let Some((i, d)) = stack.pop() {
            if d >= best.1 {
                continue;
            }
            let n = &nodes[i];
            if n.prim_count > 0 {
                for k in n.first_index..n.first_index + n.prim_count {
                    let [a, b, c] = self.corners[k as usize];
                    let q = closest_on_triangle(p, a, b, c);
                    let dq = q.distance_squared(p);
                    if dq < best.1 {
                        best = (q, dq);
                    }
                }
            } else {
                let (l, r) = (n.first_index as usize, n.first_index as usize + 1);
                let (dl, dr) = (box_dist(l), box_dist(r));
                // Visit the nearer child first (pushed last).
                if dl < dr {
                    stack.push((r, dr));
                    stack.push((l, dl));
                } else {
                    stack.push((l, dl));
                    stack.push((r, dr));
                }
            }
        }
        best.1.is_finite().then_some(best)
    }
}

/// Two-sided Möller–Trumbore intersection with a small tolerance on the
/// barycentric tests, so that a line through an edge or vertex of a closed
/// mesh is not missed by both triangles (obvhs' `RtTriangle::intersect`
/// rejects `−0.0` weights and so misses exact edge hits).
fn intersect(t: &[Vec3; 3], ray: &Ray) -> f32 {
    const EPS: f32 = 1e-6;
    let (o, d) = (Vec3::from(ray.origin), Vec3::from(ray.direction));
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 || !det.is_finite() {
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
        let s = Surface::new(&icosphere(16));
        // From the centre along +x, the sphere is hit at about 1.
        let t = s.nearest_along(Vec3::ZERO, Vec3::X, 2.0).unwrap();
        assert!((t.abs() - 1.0).abs() < 1e-2, "{t}");
        // From outside, the nearest hit is backwards along −x.
        let t = s.nearest_along(Vec3::new(1.2, 0.0, 0.0), Vec3::X, 1.0).unwrap();
        assert!((t + 0.2).abs() < 1e-2, "{t}");
        assert!(s.nearest_along(Vec3::new(3.0, 0.0, 0.0), Vec3::Y, 1.0).is_none());
        let (q, d2) = s.closest_point(Vec3::new(0.0, 2.0, 0.0)).unwrap();
        assert!((q.length() - 1.0).abs() < 1e-2 && (d2.sqrt() - 1.0).abs() < 1e-2);
        // Brute force agrees.
        let m = icosphere(16);
        for p in [Vec3::new(0.3, -0.2, 0.1), Vec3::new(1.5, 0.7, -0.4)] {
            let brute = m
                .triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| m.positions[i as usize]);
                    closest_on_triangle(p, a, b, c).distance_squared(p)
                })
                .fold(f32::INFINITY, f32::min);
            assert!((s.closest_point(p).unwrap().1 - brute).abs() < 1e-6);
        }
    }
}
