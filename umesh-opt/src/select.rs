//! Held-out selection for the differentiable method: the optimized
//! micro-mesh, its staged start, (with the shading fit) the micro-mesh
//! right after that fit and the optimized one with the smooth part of the
//! render loop's change scaled down ([`crate::DiffParams::smooth_scales`])
//! are rendered from views that training never saw, and the one with the
//! highest PSNR against the original is kept, among those whose geometry
//! error (`umesh eval`'s `error_avg`, [`umesh_query::geometry_error`]) is
//! within [`crate::DiffParams::max_distance_ratio`] of the staged start's
//! (the outline's gradients can trade the second for the first). The
//! optimization fits its training views (the loss falls at every level)
//! but on some meshes the held-out pictures get worse (BENCHMARKS.md,
//! dataset table); with this step `--method diff` is never worse than
//! `--method staged` on views it did not train on.

use serde::Serialize;
use umesh_core::{MicroMesh, TriMesh, Vec3, camera};
use umesh_raster::{Geometry, Image, RenderParams, RenderSaved, Renderer, Sh9};

/// Seed of the held-out views (not the evaluation's: `umesh eval` draws
/// its own).
const SEED: u64 = 0x5e1e_c7ed;

/// What the selection measured and kept.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Validation {
    /// Held-out views.
    pub views: usize,
    /// Their image size.
    pub resolution: u32,
    /// Mean PSNR of the staged start (dB).
    pub psnr_staged: f64,
    /// Mean PSNR of the optimized micro-mesh (dB).
    pub psnr_optimized: f64,
    /// Mean PSNR of the micro-mesh after the shading fit, before the
    /// renders (dB; `None`, null in report.json, without the fit).
    pub psnr_shaded: Option<f64>,
    /// Mean PSNR of each damped candidate (empty without them).
    pub damped: Vec<DampedPsnr>,
    /// Which one the build returns.
    pub kept: Kept,
    /// The smooth-part scale of the damped candidate kept (`None`, null in
    /// report.json, unless `kept` is `damped`).
    pub kept_smooth_scale: Option<f64>,
    /// The staged start's geometry error: the area-weighted mean distance
    /// from the original's vertices to its surface, over the original's
    /// diagonal (`umesh eval`'s `error_avg`); of what `--method staged`
    /// writes with the same options where the start is another
    /// ([`Candidates::staged_build`]).
    pub distance_staged: f64,
    /// The staged start's over that (1 unless the start is another
    /// micro-mesh than `--method staged`'s).
    pub distance_ratio_start: f64,
    /// The optimized one's over the staged one's.
    pub distance_ratio_optimized: f64,
    /// The shading fit's result's over the staged one's (`None`, null in
    /// report.json, without the fit).
    pub distance_ratio_shaded: Option<f64>,
    /// The candidates' largest ratio allowed.
    pub max_distance_ratio: f64,
}

impl Validation {
    /// The candidate with the highest held-out PSNR above the staged
    /// start's that the distance guard turned away, as `(psnr, distance
    /// ratio)`: why a build kept its start although it rendered worse.
    #[must_use]
    pub fn best_rejected(&self) -> Option<(f64, f64)> {
        let shaded = self.psnr_shaded.zip(self.distance_ratio_shaded);
        std::iter::once((self.psnr_optimized, self.distance_ratio_optimized))
            .chain(self.damped.iter().map(|d| (d.psnr, d.distance_ratio)))
            .chain(shaded)
            .filter(|&(psnr, ratio)| psnr > self.psnr_staged && ratio > self.max_distance_ratio)
            .max_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// A damped candidate's held-out PSNR.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DampedPsnr {
    /// The scale of the smooth part of the render loop's change.
    pub smooth_scale: f64,
    /// Mean PSNR (dB).
    pub psnr: f64,
    /// Its geometry error over the staged start's.
    pub distance_ratio: f64,
}

/// The micro-mesh a build returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kept {
    /// The optimized one.
    Optimized,
    /// The staged start (the optimization made held-out views worse).
    Staged,
    /// The shading fit's result (the render iterations made held-out views
    /// worse).
    Shaded,
    /// The optimized one with the smooth part of the render loop's change
    /// scaled down.
    Damped,
}

/// PSNR (colours clamped to [0, 1], all pixels) of `image` against
/// `reference`.
fn psnr(image: &Image, reference: &Image) -> f64 {
    let clamp = |c: Vec3| c.clamp(Vec3::ZERO, Vec3::ONE);
    let se: f64 = image
        .data
        .iter()
        .zip(&reference.data)
        .map(|(a, b)| f64::from((clamp(*a) - clamp(*b)).length_squared()))
        .sum();
    let mse = se / (3 * image.data.len()).max(1) as f64;
    if mse > 0.0 { -10.0 * mse.log10() } else { 100.0 }
}

/// The mean PSNR of `a` and of `b` (normalized units) against `original`
/// from `views` seeded held-out views at `resolution`².
#[must_use]
pub fn compare(
    original: &TriMesh,
    a: &MicroMesh,
    b: &MicroMesh,
    views: usize,
    resolution: u32,
) -> (f64, f64) {
    let p = psnrs(original, &[a.tessellate(), b.tessellate()], views, resolution);
    (p[0], p[1])
}

/// The mean PSNR of each of the tessellated candidates `meshes`
/// (normalized units) against `original` from `views` seeded held-out
/// views at `resolution`², view by view (one image of each alive at a
/// time: 48 views of a million micro-triangles would otherwise hold 150 MB
/// per candidate).
fn psnrs(original: &TriMesh, meshes: &[TriMesh], views: usize, resolution: u32) -> Vec<f64> {
    let p = RenderParams { width: resolution, height: resolution, ..Default::default() };
    let cams = camera::evaluation_views(views, SEED, &[], 0.0, camera::DEFAULT_FOV)
        .unwrap_or_else(|| camera::training_views(views, camera::DEFAULT_FOV));
    let sh = Sh9::default_environment();
    // Candidates of one topology (the optimized ones, the shaded one) share
    // a renderer: it holds the topology only.
    let mut renderers: Vec<Renderer> = Vec::new();
    let mut renderer_of = Vec::with_capacity(meshes.len());
    for (i, m) in meshes.iter().enumerate() {
        match meshes[..i].iter().position(|o| o.triangles == m.triangles) {
            Some(j) => renderer_of.push(renderer_of[j]),
            None => {
                renderer_of.push(renderers.len());
                renderers.push(Renderer::new(m));
            }
        }
    }
    let reference = Renderer::new(original);
    let mut geometry = Geometry::default();
    reference.prepare(&original.positions, &mut geometry);
    let (mut saved, mut want, mut got) =
        (RenderSaved::default(), Image::default(), Image::default());
    let mut sums = vec![0.0; meshes.len()];
    for cam in &cams {
        reference.forward_prepared(&geometry, cam, &sh, &p, &mut saved, &mut want);
        for ((&r, m), sum) in renderer_of.iter().zip(meshes).zip(&mut sums) {
            renderers[r].forward(&m.positions, cam, &sh, &p, &mut saved, &mut got);
            *sum += psnr(&got, &want);
        }
    }
    sums.iter().map(|s| s / cams.len().max(1) as f64).collect()
}

/// The geometry error of the tessellated micro-mesh `micro`: the same
/// measure as `umesh eval`'s `error_avg` ([`umesh_query::geometry_error`],
/// the area-weighted mean distance of `original`'s vertices at or below
/// their 99th percentile, over its diagonal); 0 for an input without extent.
fn mean_distance(original: &TriMesh, micro: &TriMesh) -> f64 {
    umesh_query::geometry_error(original, micro, &|_, _, _| {}).map_or(0.0, |e| e.avg)
}

/// The index of the first highest of `psnr` among the candidates whose
/// `ratio` is at most `max_ratio`; the last candidate (the staged start,
/// ratio 1) always qualifies.
fn choose(psnr: &[f64], ratio: &[f64], max_ratio: f64) -> usize {
    let last = psnr.len() - 1;
    let ok = |i: usize| i == last || ratio[i] <= max_ratio;
    (0..psnr.len())
        .filter(|&i| ok(i))
        .fold(last, |b, i| if psnr[i] > psnr[b] || (psnr[i] == psnr[b] && i < b) { i } else { b })
}

/// The candidates of [`select`].
#[derive(Clone, Copy)]
pub struct Candidates<'a> {
    /// The staged start.
    pub staged: &'a MicroMesh,
    /// The optimized micro-mesh.
    pub optimized: &'a MicroMesh,
    /// The shading fit's result.
    pub shaded: Option<&'a MicroMesh>,
    /// The damped ones, with their smooth-part scales.
    pub damped: &'a [(f64, MicroMesh)],
    /// What `--method staged` writes with the same options, where the
    /// staged start is another micro-mesh (the fully regularized base that
    /// `--regularize auto` kept): the geometry errors are measured against
    /// it, not against the start (`None`: against the start).
    pub staged_build: Option<&'a MicroMesh>,
}

/// Renders `original` and the candidates (normalized units) from `views`
/// seeded held-out views at `resolution`² and says which to keep: the
/// highest mean PSNR, on a tie the optimized one, then the damped ones in
/// their order, then the shaded one, then the staged one, among those
/// whose geometry error is at most `max_distance_ratio` times the staged
/// one's.
#[must_use]
pub fn select(
    original: &TriMesh,
    c: Candidates<'_>,
    views: usize,
    resolution: u32,
    max_distance_ratio: f64,
) -> Validation {
    let mut meshes = vec![c.optimized];
    meshes.extend(c.damped.iter().map(|(_, m)| m));
    meshes.extend(c.shaded);
    meshes.push(c.staged);
    let meshes: Vec<TriMesh> = meshes.iter().map(|m| m.tessellate()).collect();
    let p = psnrs(original, &meshes, views, resolution);
    let distance: Vec<f64> = meshes.iter().map(|m| mean_distance(original, m)).collect();
    let distance_start = distance[distance.len() - 1];
    let distance_staged =
        c.staged_build.map_or(distance_start, |m| mean_distance(original, &m.tessellate()));
    let ratio: Vec<f64> = distance
        .iter()
        .map(|&d| match (d, distance_staged) {
            (d, s) if s > 0.0 => d / s,
            // The staged start on the input: only as good qualifies.
            (d, _) if d <= 0.0 => 1.0,
            _ => f64::INFINITY,
        })
        .collect();
    let nd = c.damped.len();
    let (psnr_optimized, psnr_staged) = (p[0], p[p.len() - 1]);
    let psnr_shaded = c.shaded.map(|_| p[1 + nd]);
    let damped: Vec<DampedPsnr> = c
        .damped
        .iter()
        .zip(p[1..=nd].iter().zip(&ratio[1..=nd]))
        .map(|(&(smooth_scale, _), (&psnr, &distance_ratio))| DampedPsnr {
            smooth_scale,
            psnr,
            distance_ratio,
        })
        .collect();
    // The first maximum, in the order of the tie rule.
    let best = choose(&p, &ratio, max_distance_ratio);
    let (kept, kept_smooth_scale) = match best {
        0 => (Kept::Optimized, None),
        i if i <= nd => (Kept::Damped, Some(damped[i - 1].smooth_scale)),
        i if i == p.len() - 1 => (Kept::Staged, None),
        _ => (Kept::Shaded, None),
    };
    Validation {
        views,
        resolution,
        psnr_staged,
        psnr_optimized,
        psnr_shaded,
        damped,
        kept,
        kept_smooth_scale,
        distance_staged,
        distance_ratio_start: ratio[ratio.len() - 1],
        distance_ratio_optimized: ratio[0],
        distance_ratio_shaded: c.shaded.map(|_| ratio[1 + nd]),
        max_distance_ratio,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::sample;

    fn pick(
        unit: &TriMesh,
        staged: &MicroMesh,
        optimized: &MicroMesh,
        shaded: Option<&MicroMesh>,
        damped: &[(f64, MicroMesh)],
    ) -> Validation {
        select(
            unit,
            Candidates { staged, optimized, shaded, damped, staged_build: None },
            4,
            64,
            f64::INFINITY,
        )
    }

    /// A normalized noisy sphere, its staged bake, and a worse candidate:
    /// every displacement pushed to the top of the shell.
    fn sphere_staged_and_worse() -> (TriMesh, MicroMesh, MicroMesh) {
        let original = sample::noisy_sphere(16, 3);
        let mut unit = original.clone();
        umesh_core::Normalization::fit(&original).unwrap().apply(&mut unit);
        let params = umesh_bake::StagedParams { ratio: 16.0, level: 2, ..Default::default() };
        let staged = umesh_bake::build_staged(&unit, &params, &|_, _, _| {}).unwrap().micro;
        let mut worse = staged.clone();
        worse.values.iter_mut().for_each(|v| *v = 1.0);
        (unit, staged, worse)
    }

    #[test]
    fn a_candidate_too_far_from_the_original_is_not_kept() {
        // PSNRs of optimized, two damped, shaded, staged; their distance
        // ratios.
        let psnr = [50.0, 49.5, 49.0, 48.0, 47.0];
        let ratio = [1.36, 1.19, 1.0, 1.25, 1.0];
        assert_eq!(choose(&psnr, &ratio, f64::INFINITY), 0);
        assert_eq!(choose(&psnr, &ratio, 1.2), 1);
        assert_eq!(choose(&psnr, &ratio, 1.0), 2);
        // The staged start qualifies whatever its ratio; ties keep the
        // first.
        assert_eq!(choose(&[40.0, 41.0], &[2.0, 1.0], 1.0), 1);
        assert_eq!(choose(&[41.0, 41.0, 41.0], &[1.0, 1.0, 1.0], 1.2), 0);
        // On meshes: a candidate with every displacement at the top of the
        // shell lies farther from the original than the staged bake.
        let (unit, staged, worse) = sphere_staged_and_worse();
        let c = Candidates {
            staged: &worse,
            optimized: &staged,
            shaded: None,
            damped: &[],
            staged_build: None,
        };
        // The staged bake is nearer than the pushed one: a ratio below 1.
        let v = select(&unit, c, 4, 64, 1.0);
        assert_eq!(v.kept, Kept::Optimized, "{v:?}");
        assert!(v.distance_ratio_optimized < 0.7, "{v:?}");
        let c = Candidates {
            staged: &staged,
            optimized: &worse,
            shaded: None,
            damped: &[],
            staged_build: None,
        };
        let v = select(&unit, c, 4, 64, 1.0);
        assert!(v.distance_ratio_optimized > 1.5, "{v:?}");
        // The measure `umesh eval` reports as `error_avg`.
        let error = umesh_query::geometry_error(&unit, &staged.tessellate(), &|_, _, _| {});
        assert_eq!(Some(v.distance_staged), error.map(|e| e.avg));
        assert_eq!(v.distance_ratio_start, 1.0);
        // Measured against what `--method staged` writes where the start is
        // another micro-mesh: the same candidate is now within the ratio.
        let c = Candidates { staged_build: Some(&worse), ..c };
        let v = select(&unit, c, 4, 64, 1.0);
        assert_eq!(v.distance_ratio_optimized, 1.0, "{v:?}");
        assert!(v.distance_ratio_start < 0.7, "{v:?}");
        let error = umesh_query::geometry_error(&unit, &worse.tessellate(), &|_, _, _| {});
        assert_eq!(Some(v.distance_staged), error.map(|e| e.avg));
        assert_eq!(v.kept, Kept::Staged);
        assert_eq!(v.best_rejected(), None, "it rendered worse: nothing was turned away");
        // A better-rendering candidate turned away by the guard is named.
        let c = Candidates { staged: &worse, optimized: &staged, staged_build: Some(&staged), ..c };
        let v = select(&unit, c, 4, 64, 0.5);
        assert_eq!(v.kept, Kept::Staged, "{v:?}");
        assert!(v.psnr_optimized > v.psnr_staged, "{v:?}");
        assert_eq!(v.best_rejected(), Some((v.psnr_optimized, 1.0)));
    }

    #[test]
    fn the_better_micro_mesh_is_kept() {
        let (unit, staged, worse) = sphere_staged_and_worse();
        let v = pick(&unit, &staged, &worse, None, &[]);
        assert_eq!(v.kept, Kept::Staged, "{v:?}");
        assert!(v.psnr_staged > v.psnr_optimized + 1.0, "{v:?}");
        assert_eq!(v.psnr_shaded, None);
        // Equal candidates: the optimized one is kept.
        let v = pick(&unit, &staged, &staged.clone(), None, &[]);
        assert_eq!((v.kept, v.psnr_staged), (Kept::Optimized, v.psnr_optimized));
        assert_eq!(v.views, 4);
        // Three: the best one, the shaded one over the staged on a tie.
        let v = pick(&unit, &worse, &worse, Some(&staged), &[]);
        assert_eq!(v.kept, Kept::Shaded, "{v:?}");
        let v = pick(&unit, &staged, &worse, Some(&staged), &[]);
        assert_eq!(v.kept, Kept::Shaded, "{v:?}");
        let v = pick(&unit, &staged, &staged, Some(&worse), &[]);
        assert_eq!(v.kept, Kept::Optimized, "{v:?}");
        assert!(v.damped.is_empty() && v.kept_smooth_scale.is_none());
        // Damped candidates: the best one with its scale, the first of a tie.
        let damped = [(0.5, worse.clone()), (0.0, staged.clone()), (0.25, staged.clone())];
        let v = pick(&unit, &staged, &worse, Some(&worse), &damped);
        assert_eq!((v.kept, v.kept_smooth_scale), (Kept::Damped, Some(0.0)), "{v:?}");
        assert_eq!(v.damped.len(), 3);
        assert_eq!(v.damped[1].psnr, v.psnr_staged);
        assert!(v.damped[0].psnr < v.damped[1].psnr);
        assert_eq!(v.psnr_shaded, Some(v.psnr_optimized));
        // The optimized one wins a tie with a damped one.
        let v = pick(&unit, &worse, &staged, None, &damped[1..]);
        assert_eq!(v.kept, Kept::Optimized, "{v:?}");
    }
}
