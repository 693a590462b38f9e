//! The metrics of every comparison (DESIGN.md §10, rendering.md §6), as a
//! library so that benchmarks call them without files:
//!
//! - **PSNR** `10·log10(1/MSE)` over linear RGB clamped to [0, 1], per
//!   evaluation view (seeded uniform directions at least 5° from every
//!   training view), averaged over views; also masked to the union of both
//!   silhouettes. Both meshes are placed by the *original's* normalization
//!   (unit bounding-box diagonal) and rendered with the same lighting.
//! - **Shell volume** of the prismoids between values 0 and 1, in
//!   normalized units (so relative to the input diagonal cubed), and the
//!   inverted prismoids.
//! - **Geometry error** (Maggiordomo et al.'s definition): the distance of
//!   every input vertex to the nearest point of the micro-mesh over the
//!   input diagonal; the mixed-Voronoi-area-weighted mean (Meyer et al.
//!   2003) over vertices at or below the 99th percentile; the maximum;
//!   percentiles.
//! - **Isotropy** `2r/R = 4|e₁×e₂|² / (p·l₀·l₁·l₂)`, area-weighted, over base
//!   triangles and over the displaced micro-triangles.

use glam::Vec3;
use rayon::prelude::*;
use umesh_bake::Surface;
use umesh_core::{Camera, MicroMesh, Normalization, TriMesh, camera};
use umesh_raster::{EMPTY, Image, RenderParams, RenderSaved, Renderer, Sh9};

/// Options of [`evaluate`].
#[derive(Clone, Debug, PartialEq)]
pub struct EvalParams {
    /// Evaluation views.
    pub views: usize,
    /// Image size.
    pub resolution: u32,
    /// Seed of the evaluation directions.
    pub seed: u64,
    /// Size of the training view set the evaluation views avoid.
    pub training_views: usize,
    /// Minimum angle to every training view, in degrees.
    pub min_angle_deg: f32,
    /// Lighting.
    pub environment: Sh9,
    /// Keep the renders (original, micro-mesh) of every view.
    pub keep_images: bool,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            views: 16,
            resolution: 512,
            seed: 0,
            training_views: 48,
            min_angle_deg: 5.0,
            environment: Sh9::default_environment(),
            keep_images: false,
        }
    }
}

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

/// Everything [`evaluate`] measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Mean PSNR over views (infinite when every view is identical).
    pub psnr: f64,
    /// Mean masked PSNR over views.
    pub psnr_masked: f64,
    /// Per view: (PSNR, masked PSNR).
    pub per_view: Vec<(f64, f64)>,
    /// Shell volume in normalized units.
    pub shell_volume: f64,
    /// Shell volume over the input diagonal cubed (the same number, as the
    /// evaluation works in normalized units).
    pub shell_volume_rel: f64,
    /// Prismoids of negative volume.
    pub inverted_prismoids: usize,
    /// Geometry error.
    pub error: GeometryError,
    /// Isotropy of the base triangles.
    pub isotropy_base: f64,
    /// Isotropy of the displaced micro-triangles.
    pub isotropy_micro: f64,
    /// Base faces.
    pub base_faces: usize,
    /// Micro-faces.
    pub micro_faces: usize,
    /// Base faces per level 0..=5.
    pub level_histogram: [usize; 6],
    /// Renders `(original, micro)` per view when asked for.
    pub images: Vec<(Image, Image)>,
}

/// Measures `micro` (in the input's units) against `original`.
///
/// # Panics
/// When `original` has no extent.
#[must_use]
pub fn evaluate(original: &TriMesh, micro: &MicroMesh, params: &EvalParams) -> Evaluation {
    let unit = Normalization::fit(original).expect("the original has an extent");
    let mut orig = original.clone();
    unit.apply(&mut orig);
    let mut m = micro.clone();
    let s = unit.scale as f32;
    m.transform(s, -(unit.center.as_vec3() * s));
    let tess = m.tessellate();

    let (shell_volume, inverted_prismoids) = m.shell_volume();
    let error = geometry_error(&orig, &tess);
    let training = camera::training_views(params.training_views, camera::DEFAULT_FOV);
    let cams = camera::evaluation_views(
        params.views,
        params.seed,
        &training,
        params.min_angle_deg.to_radians(),
        camera::DEFAULT_FOV,
    );
    let (per_view, images) = psnr_views(&orig, &tess, &cams, params);
    let mean = |f: fn(&(f64, f64)) -> f64| {
        per_view.iter().map(f).sum::<f64>() / per_view.len().max(1) as f64
    };
    let mut level_histogram = [0usize; 6];
    for &l in m.topology.levels() {
        level_histogram[usize::from(l)] += 1;
    }
    Evaluation {
        psnr: mean(|v| v.0),
        psnr_masked: mean(|v| v.1),
        per_view,
        shell_volume,
        shell_volume_rel: shell_volume,
        inverted_prismoids,
        error,
        isotropy_base: isotropy(&m.base),
        isotropy_micro: isotropy(&tess),
        base_faces: m.base.face_count(),
        micro_faces: tess.face_count(),
        level_histogram,
        images,
    }
}

/// PSNR of `b` against `a` over all pixels, or over `mask`ed pixels.
#[must_use]
pub fn psnr(a: &Image, b: &Image, mask: Option<&[bool]>) -> f64 {
    let mut sum = 0.0f64;
    let mut n = 0usize;
    for (i, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
        if mask.is_some_and(|m| !m[i]) {
            continue;
        }
        let d = x.clamp(Vec3::ZERO, Vec3::ONE) - y.clamp(Vec3::ZERO, Vec3::ONE);
        sum += f64::from(d.length_squared());
        n += 3;
    }
    if n == 0 || sum == 0.0 {
        return f64::INFINITY;
    }
    10.0 * (1.0 / (sum / n as f64)).log10()
}

/// Per-view (PSNR, masked PSNR) and, when kept, the image pairs.
type ViewResults = (Vec<(f64, f64)>, Vec<(Image, Image)>);

fn psnr_views(orig: &TriMesh, tess: &TriMesh, cams: &[Camera], p: &EvalParams) -> ViewResults {
    let params = RenderParams { width: p.resolution, height: p.resolution, ..Default::default() };
    // One mesh at a time: the renderer of a 4M-triangle micro-mesh is large,
    // and two alive at once doubled the peak memory.
    let render_all = |mesh: &TriMesh| -> Vec<(Image, Vec<bool>)> {
        let renderer = Renderer::new(mesh);
        let mut saved = RenderSaved::default();
        cams.iter()
            .map(|cam| {
                let mut img = Image::default();
                renderer.forward(
                    &mesh.positions,
                    cam,
                    &p.environment,
                    &params,
                    &mut saved,
                    &mut img,
                );
                let covered = saved.frame.triangle.iter().map(|&t| t != EMPTY).collect();
                (img, covered)
            })
            .collect()
    };
    let a = render_all(orig);
    let b = render_all(tess);
    let mut out = Vec::with_capacity(cams.len());
    let mut images = Vec::new();
    for ((ia, ca), (ib, cb)) in a.into_iter().zip(b) {
        let mask: Vec<bool> = ca.iter().zip(&cb).map(|(x, y)| *x || *y).collect();
        out.push((psnr(&ia, &ib, None), psnr(&ia, &ib, Some(&mask))));
        if p.keep_images {
            images.push((ia, ib));
        }
    }
    (out, images)
}

/// Geometry error of `micro` with respect to the vertices of `original`
/// (both in the same units), relative to `original`'s bounding-box diagonal.
///
/// # Panics
/// When `original` has no extent.
#[must_use]
pub fn geometry_error(original: &TriMesh, micro: &TriMesh) -> GeometryError {
    let diag = original.bounding_box().expect("the original has an extent").diagonal();
    let surface = Surface::new(micro);
    let dist: Vec<f64> = original
        .positions
        .par_iter()
        .map(|&p| {
            surface.closest_point(p).map_or(f64::INFINITY, |(_, d2)| f64::from(d2).sqrt() / diag)
        })
        .collect();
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
    GeometryError {
        avg: if den > 0.0 { num / den } else { 0.0 },
        max: sorted.last().copied().unwrap_or(0.0),
        percentiles,
    }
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

/// Area-weighted mean of `2r/R` over the triangles of `mesh`.
#[must_use]
pub fn isotropy(mesh: &TriMesh) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for t in &mesh.triangles {
        let p = t.map(|i| mesh.positions[i as usize].as_dvec3());
        let l = [(p[1] - p[0]).length(), (p[2] - p[1]).length(), (p[0] - p[2]).length()];
        let c = (p[1] - p[0]).cross(p[2] - p[0]);
        let area = 0.5 * c.length();
        let denom = (l[0] + l[1] + l[2]) * l[0] * l[1] * l[2];
        if area > 0.0 && denom > 0.0 {
            num += area * 4.0 * c.length_squared() / denom;
            den += area;
        }
    }
    if den > 0.0 { num / den } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{MicroTopology, sample, vertex_normals};

    #[test]
    fn equilateral_isotropy_is_one_and_areas_sum() {
        let m = TriMesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(0.5, 3f32.sqrt() / 2.0, 0.0)],
            vec![[0, 1, 2]],
        );
        assert!((isotropy(&m) - 1.0).abs() < 1e-6);
        let s = sample::noisy_sphere(8, 1);
        let total: f64 = voronoi_areas(&s).iter().sum();
        let area: f64 = (0..s.face_count()).map(|f| s.face_area(f)).sum();
        assert!((total - area).abs() < 1e-6 * area);
    }

    #[test]
    fn a_mesh_compared_with_itself_is_perfect_and_perturbation_lowers_psnr() {
        let base = sample::noisy_sphere(6, 2);
        let dirs = vertex_normals(&base);
        let topo = MicroTopology::uniform(&base, 0).unwrap();
        let exact = MicroMesh::fit(
            base.clone(),
            dirs.clone(),
            topo.clone(),
            &vec![0.0; base.vertex_count()],
        );
        let params = EvalParams { views: 3, resolution: 64, ..Default::default() };
        let e = evaluate(&base, &exact, &params);
        assert!(e.psnr >= 100.0, "{}", e.psnr);
        assert!(e.error.max < 1e-6);
        let mut last = e.psnr;
        for amount in [0.002f32, 0.01, 0.05] {
            let d: Vec<f32> = (0..base.vertex_count())
                .map(|i| if i % 2 == 0 { amount } else { -amount })
                .collect();
            let m = MicroMesh::fit(base.clone(), dirs.clone(), topo.clone(), &d);
            let p = evaluate(&base, &m, &params).psnr;
            assert!(p < last, "{p} ≥ {last}");
            last = p;
        }
    }

    #[test]
    fn evaluation_views_never_coincide_with_training_views() {
        let train = camera::training_views(48, camera::DEFAULT_FOV);
        let eval = camera::evaluation_views(16, 0, &train, 5f32.to_radians(), camera::DEFAULT_FOV);
        for e in &eval {
            assert!(
                train
                    .iter()
                    .all(|t| e.direction().angle_between(t.direction()) > 5f32.to_radians() - 1e-4)
            );
        }
    }
}
