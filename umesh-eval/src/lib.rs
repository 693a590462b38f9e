//! umesh-eval: measures any micro-mesh — ours or another tool's — against
//! its original. It depends on no construction crate (only on the
//! vocabulary, the renderer and the spatial queries), so what it judges
//! cannot shape how it judges. The metrics (docs/metrics.md):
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
//!
//! [`Evaluation`] serializes to the keys of `umesh eval --json`
//! (docs/reports.md); infinite PSNRs (identical images) are written as the
//! string `"inf"`.
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

use glam::Vec3;
use serde::Serialize;
use umesh_core::{Camera, MicroMesh, Normalization, Progress, TriMesh, camera};
pub use umesh_query::{GeometryError, geometry_error, voronoi_areas};
use umesh_raster::{EMPTY, Geometry, Image, RenderParams, RenderSaved, Renderer, Sh9};

/// What can stop an evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum EvalError {
    /// The original is empty or has no extent (all its points coincide).
    #[error("the original mesh has no extent (no faces, or all points coincide)")]
    NoExtent,
    /// The original's extent overflows `f32` once normalized.
    #[error("the original's bounding-box diagonal {diagonal:e} is beyond single precision")]
    Overflow {
        /// The diagonal, in input units.
        diagonal: f64,
    },
    /// The number of views is out of range.
    #[error("{views} evaluation views asked for; 1..={} are allowed", EvalParams::MAX_VIEWS)]
    Views {
        /// Views asked for.
        views: usize,
    },
    /// The image size is out of range.
    #[error(
        "resolution {resolution} is outside {}..={}",
        EvalParams::MIN_RESOLUTION,
        EvalParams::MAX_RESOLUTION
    )]
    Resolution {
        /// Size asked for.
        resolution: u32,
    },
    /// No direction is far enough from every training view.
    #[error(
        "no view direction is {min_angle_deg}° away from each of the {training_views} training views"
    )]
    MinAngle {
        /// The angle asked for, in degrees.
        min_angle_deg: f32,
        /// Training views.
        training_views: usize,
    },
}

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

impl EvalParams {
    /// Most evaluation views.
    pub const MAX_VIEWS: usize = 4096;
    /// Smallest image size.
    pub const MIN_RESOLUTION: u32 = 8;
    /// Largest image size.
    pub const MAX_RESOLUTION: u32 = 8192;

    /// Checks every option.
    ///
    /// # Errors
    /// The first option out of range.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self.views == 0 || self.views > Self::MAX_VIEWS {
            return Err(EvalError::Views { views: self.views });
        }
        if !(Self::MIN_RESOLUTION..=Self::MAX_RESOLUTION).contains(&self.resolution) {
            return Err(EvalError::Resolution { resolution: self.resolution });
        }
        if !(0.0..90.0).contains(&self.min_angle_deg) {
            return Err(EvalError::MinAngle {
                min_angle_deg: self.min_angle_deg,
                training_views: self.training_views,
            });
        }
        Ok(())
    }
}

/// A PSNR in JSON: a number, or the string `"inf"` for identical images.
struct Psnr(f64);

impl Serialize for Psnr {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() { s.serialize_f64(self.0) } else { s.serialize_str("inf") }
    }
}

/// Percentiles as `{"p1": …, "p10": …}`.
struct Percentiles<'a>(&'a [(u32, f64)]);

impl Serialize for Percentiles<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (q, v) in self.0 {
            m.serialize_entry(&format!("p{q}"), v)?;
        }
        m.end()
    }
}

/// Everything [`evaluate`] measures. Serializes to the flat keys of
/// `umesh eval --json` (docs/reports.md): `psnr`, `psnr_masked`,
/// `per_view_psnr`, `per_view_psnr_masked`, `silhouette_error_share`,
/// `psnr_silhouettes_only`, `psnr_interior_only`,
/// `interior_edge_error_share`, `interior_edge_pixel_share`,
/// `psnr_interior_edges_only`, `coverage_missed`,
/// `coverage_extra`, `shell_volume`,
/// `inverted_prismoids`, `error_avg`, `error_max`, `error_percentiles`,
/// `isotropy_base`, `isotropy_micro`, `base_faces`, `micro_faces`,
/// `level_histogram`.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Mean PSNR over views (infinite when every view is identical).
    pub psnr: f64,
    /// Mean masked PSNR over views.
    pub psnr_masked: f64,
    /// Per view: (PSNR, masked PSNR).
    pub per_view: Vec<(f64, f64)>,
    /// Where the squared difference of the renders is, pooled over views.
    pub silhouettes: ErrorSplit,
    /// Shell volume in normalized units (the original's bounding-box
    /// diagonal is 1).
    pub shell_volume: f64,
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
    /// Per view when images are asked for: the subdivision level of the
    /// base face seen at each pixel of the micro-mesh render
    /// ([`NO_LEVEL`] where it shows the background), row-major like the
    /// images.
    pub level_maps: Vec<Vec<u8>>,
}

/// The renders' squared difference split between the **silhouette band**
/// (every pixel whose 3 × 3 neighbourhood either image leaves partly
/// uncovered: the outlines, their antialiasing and the background) and the
/// **interior** (the pixels whose whole neighbourhood both cover), pooled
/// over the views.
///
/// At one sample per pixel the band is where sub-pixel differences of the
/// outline flip whole pixels: the original moved by 0.04 pixel along its
/// normals renders at 47 dB against itself (nefertiti, BENCHMARKS.md), so
/// the band bounds what any micro-mesh of a different triangulation reaches,
/// and the two PSNRs say which part a change moved.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorSplit {
    /// The band's share of the squared difference (0 when there is none).
    pub share: f64,
    /// PSNR of the pooled views with only the band's difference (the
    /// interior equal).
    pub psnr_band_only: f64,
    /// PSNR with only the interior's difference (the band equal).
    pub psnr_interior_only: f64,
    /// The share of the interior's squared difference at the original's
    /// **inner edges**: interior pixels where the original's render steps
    /// by at least [`EDGE_STEP`] to a neighbour (occlusion contours inside
    /// the outline, creases, engravings). Like the band, these flip with
    /// sub-pixel differences of where an edge lies (0 when the interior
    /// has no difference).
    pub interior_edge_error_share: f64,
    /// The inner edges' share of the interior's pixels.
    pub interior_edge_pixel_share: f64,
    /// PSNR with only the inner edges' difference (everything else equal).
    pub psnr_interior_edges_only: f64,
    /// Pixels, summed over the views, that the original covers and the
    /// micro-mesh does not: where its outline lies inside the original's.
    pub coverage_missed: usize,
    /// Pixels that the micro-mesh covers and the original does not.
    pub coverage_extra: usize,
}

/// Pixels `(missed, extra)`: covered by `a` (the original) only, and by
/// `b` (the micro-mesh) only.
fn coverage_difference(covered_a: &[bool], covered_b: &[bool]) -> (usize, usize) {
    covered_a.iter().zip(covered_b).fold((0, 0), |(missed, extra), (&a, &b)| {
        (missed + usize::from(a && !b), extra + usize::from(b && !a))
    })
}

/// The step between neighbouring pixels of the original's render (in any
/// channel, linear, clamped to [0, 1] as the PSNR is) from which an
/// interior pixel counts as an inner edge ([`ErrorSplit::interior_edge_error_share`]).
/// A tenth of the range: on nefertiti 5 % of the interior's pixels, which
/// hold 64 % of its squared difference (BENCHMARKS.md, session 18).
pub const EDGE_STEP: f32 = 0.1;

/// One view's squared differences split by [`band_and_interior`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ViewSplit {
    band: f64,
    /// The whole interior's, inner edges included.
    interior: f64,
    /// The inner edges' part of `interior`.
    edges: f64,
    /// Interior pixels, and how many of them are inner edges.
    interior_pixels: usize,
    edge_pixels: usize,
    /// Values counted (three per pixel).
    values: usize,
}

impl std::ops::AddAssign for ViewSplit {
    /// Pools another view's split into this one.
    fn add_assign(&mut self, v: Self) {
        self.band += v.band;
        self.interior += v.interior;
        self.edges += v.edges;
        self.interior_pixels += v.interior_pixels;
        self.edge_pixels += v.edge_pixels;
        self.values += v.values;
    }
}

/// Squared differences of one view, split between the band, the interior
/// and the interior's inner edges (the original `a`'s steps of at least
/// [`EDGE_STEP`] to a neighbour).
fn band_and_interior(a: &Image, b: &Image, covered_a: &[bool], covered_b: &[bool]) -> ViewSplit {
    let (w, h) = (a.width as usize, a.height as usize);
    let both = |x: usize, y: usize| covered_a[y * w + x] && covered_b[y * w + x];
    let clamped = |i: usize| a.data[i].clamp(Vec3::ZERO, Vec3::ONE);
    let mut s = ViewSplit { values: 3 * w * h, ..ViewSplit::default() };
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let e = squared_difference(a.data[i], b.data[i]);
            let inside = x > 0
                && y > 0
                && x + 1 < w
                && y + 1 < h
                && (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| both(xx, yy)));
            if !inside {
                s.band += e;
                continue;
            }
            s.interior += e;
            s.interior_pixels += 1;
            let here = clamped(i);
            let edge = (y - 1..=y + 1).any(|yy| {
                (x - 1..=x + 1)
                    .any(|xx| (clamped(yy * w + xx) - here).abs().max_element() >= EDGE_STEP)
            });
            if edge {
                s.edges += e;
                s.edge_pixels += 1;
            }
        }
    }
    s
}

/// PSNR of a squared difference summed over `n` values (infinite for none).
fn pooled_psnr(sum: f64, n: usize) -> f64 {
    if n == 0 || sum == 0.0 {
        return f64::INFINITY;
    }
    10.0 * (1.0 / (sum / n as f64)).log10()
}

/// A pixel of a level map where no micro-triangle is seen.
pub const NO_LEVEL: u8 = u8::MAX;

impl Serialize for Evaluation {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let column = |k: fn(&(f64, f64)) -> f64| -> Vec<Psnr> {
            self.per_view.iter().map(|v| Psnr(k(v))).collect()
        };
        let mut m = s.serialize_map(Some(22))?;
        m.serialize_entry("psnr", &Psnr(self.psnr))?;
        m.serialize_entry("psnr_masked", &Psnr(self.psnr_masked))?;
        m.serialize_entry("per_view_psnr", &column(|v| v.0))?;
        m.serialize_entry("per_view_psnr_masked", &column(|v| v.1))?;
        m.serialize_entry("silhouette_error_share", &self.silhouettes.share)?;
        m.serialize_entry("psnr_silhouettes_only", &Psnr(self.silhouettes.psnr_band_only))?;
        m.serialize_entry("psnr_interior_only", &Psnr(self.silhouettes.psnr_interior_only))?;
        m.serialize_entry(
            "interior_edge_error_share",
            &self.silhouettes.interior_edge_error_share,
        )?;
        m.serialize_entry(
            "interior_edge_pixel_share",
            &self.silhouettes.interior_edge_pixel_share,
        )?;
        m.serialize_entry(
            "psnr_interior_edges_only",
            &Psnr(self.silhouettes.psnr_interior_edges_only),
        )?;
        m.serialize_entry("coverage_missed", &self.silhouettes.coverage_missed)?;
        m.serialize_entry("coverage_extra", &self.silhouettes.coverage_extra)?;
        m.serialize_entry("shell_volume", &self.shell_volume)?;
        m.serialize_entry("inverted_prismoids", &self.inverted_prismoids)?;
        m.serialize_entry("error_avg", &self.error.avg)?;
        m.serialize_entry("error_max", &self.error.max)?;
        m.serialize_entry("error_percentiles", &Percentiles(&self.error.percentiles))?;
        m.serialize_entry("isotropy_base", &self.isotropy_base)?;
        m.serialize_entry("isotropy_micro", &self.isotropy_micro)?;
        m.serialize_entry("base_faces", &self.base_faces)?;
        m.serialize_entry("micro_faces", &self.micro_faces)?;
        m.serialize_entry("level_histogram", &self.level_histogram)?;
        m.end()
    }
}

/// Measures `micro` (in the input's units) against `original`.
///
/// Progress stages: `"error"` (input vertices), `"render original"` and
/// `"render micro-mesh"` (views).
///
/// # Errors
/// Options out of range, an original without extent, or evaluation views
/// that cannot be placed.
pub fn evaluate(
    original: &TriMesh,
    micro: &MicroMesh,
    params: &EvalParams,
    progress: Progress<'_>,
) -> Result<Evaluation, EvalError> {
    params.validate()?;
    let unit = Normalization::fit(original).ok_or(EvalError::NoExtent)?;
    if !(unit.scale as f32).is_normal() {
        return Err(EvalError::Overflow { diagonal: 1.0 / unit.scale });
    }
    let training = camera::training_views(params.training_views, camera::DEFAULT_FOV);
    let cams = camera::evaluation_views(
        params.views,
        params.seed,
        &training,
        params.min_angle_deg.to_radians(),
        camera::DEFAULT_FOV,
    )
    .ok_or(EvalError::MinAngle {
        min_angle_deg: params.min_angle_deg,
        training_views: params.training_views,
    })?;
    let mut orig = original.clone();
    unit.apply(&mut orig);
    let mut m = micro.clone();
    unit.apply_micro(&mut m);
    let (mut triangles, mut face_of) = (Vec::new(), Vec::new());
    m.topology.triangles_into(&mut triangles, &mut face_of);
    let tess = TriMesh::new(m.positions(), triangles);
    let levels = m.topology.levels();
    let level_of: Vec<u8> = face_of.iter().map(|&f| levels[f as usize]).collect();

    let (shell_volume, inverted_prismoids) = m.shell_volume();
    let error = geometry_error(&orig, &tess, progress).ok_or(EvalError::NoExtent)?;
    let (per_view, silhouettes, images, level_maps) =
        psnr_views(&orig, &tess, &level_of, &cams, params, progress);
    let mean = |f: fn(&(f64, f64)) -> f64| {
        per_view.iter().map(f).sum::<f64>() / per_view.len().max(1) as f64
    };
    Ok(Evaluation {
        psnr: mean(|v| v.0),
        psnr_masked: mean(|v| v.1),
        per_view,
        silhouettes,
        shell_volume,
        inverted_prismoids,
        error,
        isotropy_base: isotropy(&m.base),
        isotropy_micro: isotropy(&tess),
        base_faces: m.base.face_count(),
        micro_faces: tess.face_count(),
        level_histogram: m.topology.level_histogram(),
        images,
        level_maps,
    })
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
        sum += squared_difference(*x, *y);
        n += 3;
    }
    pooled_psnr(sum, n)
}

/// The squared difference of two pixels, clamped to [0, 1] as PSNR counts
/// them.
fn squared_difference(x: Vec3, y: Vec3) -> f64 {
    let d = x.clamp(Vec3::ZERO, Vec3::ONE) - y.clamp(Vec3::ZERO, Vec3::ONE);
    f64::from(d.length_squared())
}

/// Per-view (PSNR, masked PSNR), the pooled split and, when kept, the image
/// pairs and level maps.
type ViewResults = (Vec<(f64, f64)>, ErrorSplit, Vec<(Image, Image)>, Vec<Vec<u8>>);

fn psnr_views(
    orig: &TriMesh,
    tess: &TriMesh,
    level_of: &[u8],
    cams: &[Camera],
    p: &EvalParams,
    progress: Progress<'_>,
) -> ViewResults {
    let params = RenderParams { width: p.resolution, height: p.resolution, ..Default::default() };
    // One mesh at a time: the renderer of a 4M-triangle micro-mesh is large,
    // and two alive at once doubled the peak memory.
    // Per view: the image, which pixels are covered, and (for the
    // micro-mesh when images are kept) the level seen at each pixel.
    let render_all = |mesh: &TriMesh, levels: Option<&[u8]>, stage: &str| {
        let renderer = Renderer::new(mesh);
        // The views share the vertex normals, as the diff loop's do.
        let mut geometry = Geometry::default();
        renderer.prepare(&mesh.positions, &mut geometry);
        let mut saved = RenderSaved::default();
        progress(stage, 0, cams.len() as u64);
        cams.iter()
            .enumerate()
            .map(|(k, cam)| {
                let mut img = Image::default();
                renderer.forward_prepared(
                    &geometry,
                    cam,
                    &p.environment,
                    &params,
                    &mut saved,
                    &mut img,
                );
                progress(stage, k as u64 + 1, cams.len() as u64);
                let triangles = &saved.frame.triangle;
                let covered: Vec<bool> = triangles.iter().map(|&t| t != EMPTY).collect();
                let level_map: Vec<u8> = levels.map_or_else(Vec::new, |l| {
                    triangles
                        .iter()
                        .map(|&t| if t == EMPTY { NO_LEVEL } else { l[t as usize] })
                        .collect()
                });
                (img, covered, level_map)
            })
            .collect::<Vec<_>>()
    };
    let a = render_all(orig, None, "render original");
    let b = render_all(tess, p.keep_images.then_some(level_of), "render micro-mesh");
    let mut out = Vec::with_capacity(cams.len());
    let (mut images, mut level_maps) = (Vec::new(), Vec::new());
    let mut sum = ViewSplit::default();
    let (mut missed, mut extra) = (0, 0);
    for ((ia, ca, _), (ib, cb, lb)) in a.into_iter().zip(b) {
        let mask: Vec<bool> = ca.iter().zip(&cb).map(|(x, y)| *x || *y).collect();
        out.push((psnr(&ia, &ib, None), psnr(&ia, &ib, Some(&mask))));
        sum += band_and_interior(&ia, &ib, &ca, &cb);
        let (m, x) = coverage_difference(&ca, &cb);
        (missed, extra) = (missed + m, extra + x);
        if p.keep_images {
            images.push((ia, ib));
            level_maps.push(lb);
        }
    }
    let ViewSplit { band, interior, edges, values: n, .. } = sum;
    let split = ErrorSplit {
        share: if band + interior > 0.0 { band / (band + interior) } else { 0.0 },
        psnr_band_only: pooled_psnr(band, n),
        psnr_interior_only: pooled_psnr(interior, n),
        interior_edge_error_share: if interior > 0.0 { edges / interior } else { 0.0 },
        interior_edge_pixel_share: if sum.interior_pixels > 0 {
            sum.edge_pixels as f64 / sum.interior_pixels as f64
        } else {
            0.0
        },
        psnr_interior_edges_only: pooled_psnr(edges, n),
        coverage_missed: missed,
        coverage_extra: extra,
    };
    (out, split, images, level_maps)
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
    fn equilateral_isotropy_is_one() {
        let m = TriMesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(0.5, 3f32.sqrt() / 2.0, 0.0)],
            vec![[0, 1, 2]],
        );
        assert!((isotropy(&m) - 1.0).abs() < 1e-6);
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
        let e = evaluate(&base, &exact, &params, &|_, _, _| {}).unwrap();
        assert!(e.psnr >= 100.0, "{}", e.psnr);
        assert!(e.error.max < 1e-6);
        let mut last = e.psnr;
        for amount in [0.002f32, 0.01, 0.05] {
            let d: Vec<f32> = (0..base.vertex_count())
                .map(|i| if i % 2 == 0 { amount } else { -amount })
                .collect();
            let m = MicroMesh::fit(base.clone(), dirs.clone(), topo.clone(), &d);
            let p = evaluate(&base, &m, &params, &|_, _, _| {}).unwrap().psnr;
            assert!(p < last, "{p} ≥ {last}");
            last = p;
        }
    }

    /// A small sphere and its micro-mesh at level 0 with zero
    /// displacement: the same surface.
    fn flat_sphere() -> (TriMesh, MicroMesh) {
        let base = sample::noisy_sphere(4, 2);
        let topo = MicroTopology::uniform(&base, 0).unwrap();
        let zero = vec![0.0; base.vertex_count()];
        let m = MicroMesh::fit(base.clone(), vertex_normals(&base), topo, &zero);
        (base, m)
    }

    #[test]
    fn evaluations_serialize_to_the_documented_keys() {
        let (base, m) = flat_sphere();
        let params = EvalParams { views: 2, resolution: 32, ..Default::default() };
        let e = evaluate(&base, &m, &params, &|_, _, _| {}).unwrap();
        let v = serde_json::to_value(&e).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        let mut want = vec![
            "psnr",
            "psnr_masked",
            "per_view_psnr",
            "per_view_psnr_masked",
            "silhouette_error_share",
            "psnr_silhouettes_only",
            "psnr_interior_only",
            "interior_edge_error_share",
            "interior_edge_pixel_share",
            "psnr_interior_edges_only",
            "coverage_missed",
            "coverage_extra",
            "shell_volume",
            "inverted_prismoids",
            "error_avg",
            "error_max",
            "error_percentiles",
            "isotropy_base",
            "isotropy_micro",
            "base_faces",
            "micro_faces",
            "level_histogram",
        ];
        want.sort_unstable();
        let mut keys = keys;
        keys.sort_unstable();
        assert_eq!(keys, want);
        // Identical renders: PSNR is infinite, written as "inf".
        assert_eq!(v["psnr"], "inf");
        assert_eq!(v["psnr_silhouettes_only"], "inf");
        assert_eq!(v["silhouette_error_share"], 0.0);
        assert_eq!(
            (v["coverage_missed"].as_u64(), v["coverage_extra"].as_u64()),
            (Some(0), Some(0))
        );
        assert_eq!(v["per_view_psnr"].as_array().unwrap().len(), 2);
        assert!(v["error_percentiles"]["p99"].is_number());
    }

    #[test]
    fn a_shrunk_micro_mesh_misses_pixels_and_a_grown_one_adds_them() {
        let (base, flat) = flat_sphere();
        let params = EvalParams { views: 3, resolution: 48, ..Default::default() };
        let moved = |d: f32| {
            let d = vec![d; base.vertex_count()];
            MicroMesh::fit(base.clone(), vertex_normals(&base), flat.topology.clone(), &d)
        };
        let shrunk = evaluate(&base, &moved(-0.05), &params, &|_, _, _| {}).unwrap();
        let grown = evaluate(&base, &moved(0.05), &params, &|_, _, _| {}).unwrap();
        let (s, g) = (shrunk.silhouettes, grown.silhouettes);
        assert!(s.coverage_missed > 20 && s.coverage_extra == 0, "{s:?}");
        assert!(g.coverage_extra > 20 && g.coverage_missed == 0, "{g:?}");
        assert_eq!(
            coverage_difference(&[true, true, false, false], &[true, false, true, false]),
            (1, 1)
        );
    }

    #[test]
    fn the_split_puts_outline_pixels_in_the_band() {
        // 5 × 5: the original covers all, the micro-mesh all but a corner.
        let (w, h) = (5u32, 5u32);
        let a = Image::filled(w, h, Vec3::splat(0.5));
        let mut b = a.clone();
        let ca = vec![true; 25];
        let mut cb = ca.clone();
        cb[0] = false;
        b.data[0] = Vec3::ZERO;
        // The centre pixel (2, 2) is interior; (1, 1) touches the corner.
        b.data[12] = Vec3::splat(0.6);
        let v = band_and_interior(&a, &b, &ca, &cb);
        let (band, interior, n) = (v.band, v.interior, v.values);
        assert_eq!(n, 75);
        assert!((interior - 0.03).abs() < 1e-6, "{interior}");
        assert!((band - 0.75).abs() < 1e-6, "{band}");
        // The original is flat: no inner edges.
        assert_eq!((v.interior_pixels, v.edge_pixels, v.edges), (8, 0, 0.0));
        b.data[6] = Vec3::splat(0.6);
        let v2 = band_and_interior(&a, &b, &ca, &cb);
        assert!((v2.band - band - 0.03).abs() < 1e-6 && v2.interior == interior);
        // The pooled PSNRs add up to the whole: 10^(−p/10) sums.
        let (sb, si) = (pooled_psnr(band, n), pooled_psnr(interior, n));
        let whole = pooled_psnr(band + interior, n);
        let sum = 10f64.powf(-sb / 10.0) + 10f64.powf(-si / 10.0);
        assert!((10f64.powf(-whole / 10.0) - sum).abs() < 1e-12);
        assert_eq!(pooled_psnr(0.0, n), f64::INFINITY);
    }

    #[test]
    fn inner_edges_are_the_interior_pixels_next_to_a_step_of_the_original() {
        // 7 × 7, all covered by both; the original steps by just over EDGE_STEP
        // between columns 3 and 4, and by just under it between rows 4 and
        // 5 of columns 0–2.
        let (w, h) = (7u32, 7u32);
        let mut a = Image::filled(w, h, Vec3::splat(0.2));
        for y in 0..7 {
            for x in 4..7 {
                a.data[y * 7 + x] = Vec3::new(0.2, 0.2 + 1.01 * EDGE_STEP, 0.2);
            }
        }
        for y in 5..7 {
            for x in 0..3 {
                a.data[y * 7 + x] = Vec3::splat(0.2 + 0.99 * EDGE_STEP);
            }
        }
        let covered = vec![true; 49];
        let mut b = a.clone();
        // A difference on the step (3, 3), one beside the weak step (1, 4),
        // one away from both (1, 1).
        for (i, d) in [(3 * 7 + 3, 0.1f32), (4 * 7 + 1, 0.2), (7 + 1, 0.3)] {
            b.data[i] += Vec3::new(d, 0.0, 0.0);
        }
        let v = band_and_interior(&a, &b, &covered, &covered);
        // Interior: x, y in 1..=5. Edges: columns 3 and 4 of it.
        assert_eq!((v.interior_pixels, v.edge_pixels), (25, 10));
        assert!((v.edges - 0.01).abs() < 1e-6, "{v:?}");
        assert!((v.interior - 0.14).abs() < 1e-6, "{v:?}");
        assert_eq!(v.band, 0.0);
        // Remove the step: no edges.
        let flat = Image::filled(w, h, Vec3::splat(0.2));
        let v = band_and_interior(&flat, &flat, &covered, &covered);
        assert_eq!((v.edge_pixels, v.edges), (0, 0.0));
    }

    #[test]
    fn bad_options_are_errors() {
        let (base, m) = flat_sphere();
        let run = |p: EvalParams| evaluate(&base, &m, &p, &|_, _, _| {}).err();
        let d = EvalParams::default;
        assert_eq!(
            run(EvalParams { views: 1_000_000, ..d() }),
            Some(EvalError::Views { views: 1_000_000 })
        );
        assert_eq!(run(EvalParams { views: 0, ..d() }), Some(EvalError::Views { views: 0 }));
        assert_eq!(
            run(EvalParams { resolution: 4, ..d() }),
            Some(EvalError::Resolution { resolution: 4 })
        );
        assert!(matches!(
            run(EvalParams { min_angle_deg: 80.0, ..d() }),
            Some(EvalError::MinAngle { .. })
        ));
        let point = TriMesh::new(vec![Vec3::ONE; 3], vec![[0, 1, 2]]);
        assert_eq!(evaluate(&point, &m, &d(), &|_, _, _| {}).err(), Some(EvalError::NoExtent));
    }

    #[test]
    fn evaluation_views_never_coincide_with_training_views() {
        let train = camera::training_views(48, camera::DEFAULT_FOV);
        let eval = camera::evaluation_views(16, 0, &train, 5f32.to_radians(), camera::DEFAULT_FOV)
            .unwrap();
        for e in &eval {
            assert!(
                train
                    .iter()
                    .all(|t| e.direction().angle_between(t.direction()) > 5f32.to_radians() - 1e-4)
            );
        }
    }
}
