//! Displacement directions of the base vertices.
//!
//! A micro-vertex near base vertex `v` moves along (about) `v`'s
//! direction; where that direction points away from one of `v`'s faces,
//! the prismoid over that face folds and rays of neighbouring micro-vertices
//! cross. The *maximum-visibility* direction (the idea of micromesh-tools'
//! `max_visibility` directions) is the centre of the smallest spherical cap
//! that holds the unit normals of all of `v`'s faces: it maximizes the
//! smallest `n_f · d`, so every incident face sees it as much as possible.

use glam::{DVec3, Vec3};
use umesh_core::TriMesh;

/// Vertices with more incident faces than this keep their area-weighted
/// normal (the exact cap search below costs `k⁴`).
const MAX_VALENCE: usize = 24;

/// The direction of every vertex of `mesh` that maximizes the smallest dot
/// product with the unit normals of its faces (unit length); the
/// area-weighted normal where no direction sees every face from the front,
/// where a vertex has more than 24 faces, or where the normal does better.
/// Zero for vertices without a face of non-zero area.
#[must_use]
pub fn max_visibility_directions(mesh: &TriMesh) -> Vec<Vec3> {
    let nv = mesh.vertex_count();
    let mut faces: Vec<Vec<DVec3>> = vec![Vec::new(); nv];
    let mut normal = vec![DVec3::ZERO; nv];
    for (f, t) in mesh.triangles.iter().enumerate() {
        let c = mesh.face_cross(f);
        let Some(n) = c.try_normalize() else { continue };
        for &v in t {
            if let (Some(list), Some(acc)) = (faces.get_mut(v as usize), normal.get_mut(v as usize))
            {
                list.push(n);
                *acc += c;
            }
        }
    }
    faces
        .iter()
        .zip(&normal)
        .map(|(normals, acc)| {
            let fallback = acc.normalize_or_zero();
            let worst = |d: DVec3| normals.iter().map(|n| n.dot(d)).fold(f64::INFINITY, f64::min);
            let best = (normals.len() <= MAX_VALENCE)
                .then(|| smallest_cap(normals))
                .flatten()
                .filter(|&d| worst(d) > 0.0 && worst(d) >= worst(fallback));
            best.unwrap_or(fallback).as_vec3()
        })
        .collect()
}

/// The centre of the smallest spherical cap that holds every unit vector of
/// `normals`, among the caps spanned by one, two or three of them (the
/// smallest enclosing cap is always one of these); `None` when none holds
/// them all within a hemisphere.
fn smallest_cap(normals: &[DVec3]) -> Option<DVec3> {
    const EPS: f64 = 1e-9;
    let k = normals.len();
    let mut best: Option<(DVec3, f64)> = None;
    let mut consider = |d: DVec3| {
        let corr = normals.iter().map(|n| n.dot(d)).fold(f64::INFINITY, f64::min);
        if corr > 0.0 && best.is_none_or(|b| corr > b.1 + EPS) {
            best = Some((d, corr));
        }
    };
    for i in 0..k {
        consider(normals[i]);
        for j in i + 1..k {
            if let Some(d) = (normals[i] + normals[j]).try_normalize() {
                consider(d);
            }
            for l in j + 1..k {
                // Equidistant from the three: d ⟂ (n_j − n_i) and (n_l − n_i).
                let c = (normals[j] - normals[i]).cross(normals[l] - normals[i]);
                if let Some(d) = c.try_normalize() {
                    consider(if d.dot(normals[i]) < 0.0 { -d } else { d });
                }
            }
        }
    }
    best.map(|b| b.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use umesh_core::{sample, vertex_normals};

    #[test]
    fn a_flat_fan_and_a_sphere_keep_their_normals() {
        let s = sample::icosphere(6);
        for (d, n) in max_visibility_directions(&s).iter().zip(vertex_normals(&s)) {
            assert!(d.dot(n) > 0.999, "{d} vs {n}");
        }
    }

    #[test]
    fn an_uneven_fan_gets_the_cap_centre_not_the_area_average() {
        // Apex at the origin; one huge face tilted towards +x and three
        // small ones tilted towards −x: the area-weighted normal leans to
        // the big face, the cap centre is +z by symmetry of the extremes.
        let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        let mesh = TriMesh::new(
            vec![
                p(0., 0., 0.),
                p(10., -10., -3.),
                p(10., 10., -3.),
                p(-1., 1., -0.3),
                p(-1., -1., -0.3),
            ],
            vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]],
        );
        let d = max_visibility_directions(&mesh)[0];
        let n = vertex_normals(&mesh)[0];
        let worst = |d: Vec3| {
            (0..4).map(|f| mesh.face_cross(f).normalize().as_vec3().dot(d)).fold(1.0, f32::min)
        };
        assert!(worst(d) > worst(n) + 0.01, "{d}: {} vs normal {n}: {}", worst(d), worst(n));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// No direction on a fine sample of the sphere does better.
        #[test]
        fn the_cap_centre_is_optimal(raw in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.2f64..1.0), 1..9)) {
            let normals: Vec<DVec3> = raw.iter().map(|&(x, y, z)| DVec3::new(x, y, z).normalize()).collect();
            let worst = |d: DVec3| normals.iter().map(|n| n.dot(d)).fold(f64::INFINITY, f64::min);
            let d = smallest_cap(&normals).unwrap();
            prop_assert!((d.length() - 1.0).abs() < 1e-9);
            for i in 0..2000 {
                let z = 1.0 - (i as f64 + 0.5) / 1000.0;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let a = i as f64 * 2.399_963;
                let probe = DVec3::new(r * a.cos(), r * a.sin(), z);
                prop_assert!(worst(probe) <= worst(d) + 1e-9, "{probe} beats {d}");
            }
        }
    }
}
