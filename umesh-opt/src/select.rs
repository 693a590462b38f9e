//! Held-out selection for the differentiable method: the optimized
//! micro-mesh, its staged start and (with the shading fit) the micro-mesh
//! right after that fit are rendered from views that training never saw,
//! and the one with the highest PSNR against the original is kept. The
//! optimization fits its training views (the loss falls at every level)
//! but on some meshes the held-out pictures get worse (BENCHMARKS.md,
//! dataset table); with this step `--method diff` is never worse than
//! `--method staged` on views it did not train on.

use serde::Serialize;
use umesh_core::{MicroMesh, TriMesh, Vec3, camera};
use umesh_raster::{Image, RenderParams, RenderSaved, Renderer, Sh9};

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
    /// renders (dB; absent without the fit).
    pub psnr_shaded: Option<f64>,
    /// Which one the build returns.
    pub kept: Kept,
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
    let p = psnrs(original, &[a, b], views, resolution);
    (p[0], p[1])
}

/// The mean PSNR of each of `candidates` (normalized units) against
/// `original` from `views` seeded held-out views at `resolution`², view by
/// view (one image of each alive at a time: 48 views of a million
/// micro-triangles would otherwise hold 150 MB per candidate).
fn psnrs(original: &TriMesh, candidates: &[&MicroMesh], views: usize, resolution: u32) -> Vec<f64> {
    let p = RenderParams { width: resolution, height: resolution, ..Default::default() };
    let cams = camera::evaluation_views(views, SEED, &[], 0.0, camera::DEFAULT_FOV)
        .unwrap_or_else(|| camera::training_views(views, camera::DEFAULT_FOV));
    let sh = Sh9::default_environment();
    let meshes: Vec<TriMesh> = candidates.iter().map(|m| m.tessellate()).collect();
    let renderers: Vec<Renderer> = meshes.iter().map(Renderer::new).collect();
    let reference = Renderer::new(original);
    let (mut saved, mut want, mut got) =
        (RenderSaved::default(), Image::default(), Image::default());
    let mut sums = vec![0.0; candidates.len()];
    for cam in &cams {
        reference.forward(&original.positions, cam, &sh, &p, &mut saved, &mut want);
        for ((r, m), sum) in renderers.iter().zip(&meshes).zip(&mut sums) {
            r.forward(&m.positions, cam, &sh, &p, &mut saved, &mut got);
            *sum += psnr(&got, &want);
        }
    }
    sums.iter().map(|s| s / cams.len().max(1) as f64).collect()
}

/// Renders `original`, `staged`, `optimized` and `shaded` (normalized
/// units) from `views` seeded held-out views at `resolution`² and says
/// which to keep (on a tie the optimized one, then the shaded one).
#[must_use]
pub fn select(
    original: &TriMesh,
    staged: &MicroMesh,
    optimized: &MicroMesh,
    shaded: Option<&MicroMesh>,
    views: usize,
    resolution: u32,
) -> Validation {
    let mut candidates = vec![optimized, staged];
    candidates.extend(shaded);
    let p = psnrs(original, &candidates, views, resolution);
    let (psnr_optimized, psnr_staged, psnr_shaded) = (p[0], p[1], p.get(2).copied());
    let kept = if psnr_optimized >= psnr_staged && psnr_shaded.is_none_or(|s| psnr_optimized >= s) {
        Kept::Optimized
    } else if psnr_shaded.is_some_and(|s| s >= psnr_staged) {
        Kept::Shaded
    } else {
        Kept::Staged
    };
    Validation { views, resolution, psnr_staged, psnr_optimized, psnr_shaded, kept }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::sample;

    #[test]
    fn the_better_micro_mesh_is_kept() {
        let original = sample::noisy_sphere(16, 3);
        let mut unit = original.clone();
        umesh_core::Normalization::fit(&original).unwrap().apply(&mut unit);
        let params = umesh_bake::StagedParams { ratio: 16.0, level: 2, ..Default::default() };
        let staged = umesh_bake::build_staged(&unit, &params, &|_, _, _| {}).unwrap().micro;
        // A worse candidate: every displacement pushed to the top of the shell.
        let mut worse = staged.clone();
        worse.values.iter_mut().for_each(|v| *v = 1.0);
        let v = select(&unit, &staged, &worse, None, 4, 64);
        assert_eq!(v.kept, Kept::Staged, "{v:?}");
        assert!(v.psnr_staged > v.psnr_optimized + 1.0, "{v:?}");
        assert_eq!(v.psnr_shaded, None);
        // Equal candidates: the optimized one is kept.
        let v = select(&unit, &staged, &staged.clone(), None, 4, 64);
        assert_eq!((v.kept, v.psnr_staged), (Kept::Optimized, v.psnr_optimized));
        assert_eq!(v.views, 4);
        // Three: the best one, the shaded one over the staged on a tie.
        let v = select(&unit, &worse, &worse, Some(&staged), 4, 64);
        assert_eq!(v.kept, Kept::Shaded, "{v:?}");
        let v = select(&unit, &staged, &worse, Some(&staged), 4, 64);
        assert_eq!(v.kept, Kept::Shaded, "{v:?}");
        let v = select(&unit, &staged, &staged, Some(&worse), 4, 64);
        assert_eq!(v.kept, Kept::Optimized, "{v:?}");
    }
}
