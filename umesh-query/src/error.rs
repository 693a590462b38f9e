//! The geometry error: how far a mesh's vertices lie from another mesh's
//! surface. One definition for `umesh eval`'s report and for the
//! differentiable build's held-out selection, which keeps only candidates
//! within a ratio of the staged start's error.

use rayon::prelude::*;
use umesh_core::{Progress, TriMesh};

use crate::{Scratch, Surface};

/// Distance statistics of the input vertices to the micro-mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryError {
    /// Area-weighted mean over vertices at or below the 99th percentile.
    pub avg: f64,
    /// Maximum (one-sided Hausdorff).
    pub max: f64,
    /// `(percentile, value)` for 1, 10, 20, …, 90, 99.
    pub percentiles: Vec<(u32, f64)>,
}

/// Geometry error of `micro` with respect to the vertices of `original`
/// (both in the same units), relative to `original`'s bounding-box diagonal;
/// `None` when `original` has no extent. Progress stage `"error"`.
#[must_use]
pub fn geometry_error(
    original: &TriMesh,
    micro: &TriMesh,
    progress: Progress<'_>,
) -> Option<GeometryError> {
    let diag = original.bounding_box()?.diagonal();
    if !(diag > 0.0 && diag.is_finite()) {
        return None;
    }
    let surface = Surface::new(micro);
    let n = original.vertex_count();
    let done = std::sync::atomic::AtomicU64::new(0);
    progress("error", 0, n as u64);
    let chunk = 16_384;
    let mut dist = vec![f64::INFINITY; n];
    dist.par_chunks_mut(chunk).enumerate().for_each_init(Scratch::default, |scratch, (c, out)| {
        for (k, d) in out.iter_mut().enumerate() {
            let p = original.positions[c * chunk + k];
            if let Some(q) = surface.closest_point(p, scratch) {
                *d = f64::from(q.distance_squared).sqrt() / diag;
            }
        }
        let k = done.fetch_add(out.len() as u64, std::sync::atomic::Ordering::Relaxed);
        progress("error", k + out.len() as u64, n as u64);
    });
    let area = voronoi_areas(original);
    let mut sorted: Vec<f64> = dist.iter().copied().filter(|d| d.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let pct = |q: f64| -> f64 {
        if sorted.is_empty() {
            return 0.0;
        }
        let i = ((q / 100.0) * (sorted.len() - 1) as f64).round() as usize;
        sorted[i.min(sorted.len() - 1)]
    };
    let p99 = pct(99.0);
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (d, a) in dist.iter().zip(&area) {
        if *d <= p99 {
            num += d * a;
            den += a;
        }
    }
    let percentiles = [1, 10, 20, 30, 40, 50, 60, 70, 80, 90, 99]
        .iter()
        .map(|&q| (q, pct(f64::from(q))))
        .collect();
    Some(GeometryError {
        avg: if den > 0.0 { num / den } else { 0.0 },
        max: sorted.last().copied().unwrap_or(0.0),
        percentiles,
    })
}

/// Mixed Voronoi area of every vertex (Meyer, Desbrun, Schröder & Barr 2003):
/// the Voronoi share of each non-obtuse triangle, half or a quarter of an
/// obtuse one's area.
#[must_use]
pub fn voronoi_areas(mesh: &TriMesh) -> Vec<f64> {
    let mut a = vec![0.0f64; mesh.vertex_count()];
    for t in &mesh.triangles {
        let p = t.map(|i| mesh.positions[i as usize].as_dvec3());
        let area = 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length();
        if area == 0.0 {
            continue;
        }
        let angle_obtuse = |k: usize| (p[(k + 1) % 3] - p[k]).dot(p[(k + 2) % 3] - p[k]) < 0.0;
        let obtuse = (0..3).find(|&k| angle_obtuse(k));
        for k in 0..3 {
            let share = match obtuse {
                Some(o) if o == k => area / 2.0,
                Some(_) => area / 4.0,
                None => {
                    // (|e_kj|² cot ∠l + |e_kl|² cot ∠j) / 8.
                    let (j, l) = ((k + 1) % 3, (k + 2) % 3);
                    let cot = |v: usize| {
                        let (x, y) = (p[(v + 1) % 3] - p[v], p[(v + 2) % 3] - p[v]);
                        x.dot(y) / x.cross(y).length()
                    };
                    ((p[j] - p[k]).length_squared() * cot(l)
                        + (p[l] - p[k]).length_squared() * cot(j))
                        / 8.0
                }
            };
            a[t[k] as usize] += share;
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;
    use umesh_core::sample;

    #[test]
    fn areas_sum_to_the_surface_area() {
        let s = sample::noisy_sphere(8, 1);
        let total: f64 = voronoi_areas(&s).iter().sum();
        let area: f64 = (0..s.face_count()).map(|f| s.face_area(f)).sum();
        assert!((total - area).abs() < 1e-6 * area);
    }

    #[test]
    fn a_mesh_is_at_no_distance_from_itself_and_a_scaled_one_at_its_offset() {
        let s = sample::icosphere(4);
        let e = geometry_error(&s, &s, &|_, _, _| {}).unwrap();
        assert!(e.avg < 1e-6 && e.max < 1e-6, "{e:?}");
        // Every vertex 0.1 from the grown sphere's surface (its vertices
        // are on it; its flat faces lie inside, so a little less).
        let grown =
            TriMesh::new(s.positions.iter().map(|&p| p * 1.1).collect(), s.triangles.clone());
        let diag = s.bounding_box().unwrap().diagonal();
        let e = geometry_error(&s, &grown, &|_, _, _| {}).unwrap();
        assert!((e.max * diag - 0.1).abs() < 0.01, "{e:?}");
        assert!(e.avg <= e.max && e.avg * diag > 0.08, "{e:?}");
        let flat = TriMesh::new(vec![Vec3::ZERO; 3], vec![[0, 1, 2]]);
        assert!(geometry_error(&flat, &s, &|_, _, _| {}).is_none());
    }
}
