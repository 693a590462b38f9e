//! The three criteria: visual (Algorithm 1), Chamfer, uniform.

use crate::{Criterion, Tessellated};
use glam::Vec3;
use rayon::prelude::*;
use umesh_core::{Camera, TriMesh, camera};
use umesh_query::{Scratch, Surface};
use umesh_raster::{EMPTY, Geometry, Image, RenderParams, RenderSaved, Renderer, Sh9};

/// Algorithm 1: per base face, the L1 image error (summed over RGB) of the
/// pixels that show it, over the training views, against the original's
/// renders; hard rasterization (no antialiasing), the training lighting.
/// One addition: a pixel the original covers and the micro-mesh misses (a
/// silhouette that a coarse level pulls in) counts for the base face
/// nearest to the original's triangle there; Algorithm 1 counts only the
/// face's own pixels, so a coarse face whose silhouette shrinks looked
/// better than it was (+0.3 dB on nefertiti at equal size, BENCHMARKS.md).
#[derive(Clone, Debug)]
pub struct Visual {
    cameras: Vec<Camera>,
    references: Vec<Image>,
    /// The original's triangle id at each reference pixel.
    reference_ids: Vec<Vec<u32>>,
    /// The original's triangle centroids.
    centroids: Vec<Vec3>,
    /// Pixels the original covers, over all views.
    covered: usize,
    sh: Sh9,
    params: RenderParams,
}

impl Visual {
    /// Views of the default criterion (the training views' count).
    pub const DEFAULT_VIEWS: usize = 48;
    /// Image size of the default criterion.
    pub const DEFAULT_RESOLUTION: u32 = 512;

    /// The criterion of `original` (normalized like the micro-meshes it
    /// will judge) over `views` training views at `resolution`².
    ///
    /// # Panics
    /// When `views` or `resolution` is 0.
    #[must_use]
    pub fn new(original: &TriMesh, views: usize, resolution: u32) -> Self {
        assert!(views > 0 && resolution > 0, "at least one view of at least one pixel");
        let cameras = camera::training_views(views, camera::DEFAULT_FOV);
        let sh = Sh9::default_environment();
        let params = RenderParams {
            width: resolution,
            height: resolution,
            antialias: false,
            ..Default::default()
        };
        let renderer = Renderer::new(original);
        let mut geometry = Geometry::default();
        renderer.prepare(&original.positions, &mut geometry);
        let mut saved = RenderSaved::default();
        let mut reference_ids = Vec::new();
        let references = cameras
            .iter()
            .map(|cam| {
                let mut img = Image::default();
                renderer.forward_prepared(&geometry, cam, &sh, &params, &mut saved, &mut img);
                reference_ids.push(saved.frame.triangle.clone());
                img
            })
            .collect();
        let covered = reference_ids.iter().flatten().filter(|&&t| t != EMPTY).count();
        let centroids = original
            .triangles
            .iter()
            .map(|t| t.iter().map(|&i| original.positions[i as usize]).sum::<Vec3>() / 3.0)
            .collect();
        Self { cameras, references, reference_ids, centroids, covered, sh, params }
    }

    /// The views.
    #[must_use]
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }
}

impl Criterion for Visual {
    fn name(&self) -> &'static str {
        "visual"
    }

    /// The pixels the original covers (an error of 1 per pixel).
    fn scale(&self) -> f64 {
        self.covered.max(1) as f64
    }

    fn face_errors(&self, micro: &Tessellated<'_>) -> Vec<f64> {
        let renderer = Renderer::new(micro.mesh);
        let mut geometry = Geometry::default();
        renderer.prepare(&micro.mesh.positions, &mut geometry);
        let mut saved = RenderSaved::default();
        let mut img = Image::default();
        let mut errors = vec![0.0f64; micro.base_faces];
        // The base face nearest to each of the original's triangles, for the
        // pixels the micro-mesh misses.
        let onto = Surface::new(micro.mesh);
        let nearest: Vec<u32> = self
            .centroids
            .par_iter()
            .map_init(Scratch::default, |scratch, &p| {
                onto.closest_point(p, scratch).map_or(u32::MAX, |h| micro.faces[h.face as usize])
            })
            .collect();
        for ((cam, reference), ids) in
            self.cameras.iter().zip(&self.references).zip(&self.reference_ids)
        {
            renderer.forward_prepared(&geometry, cam, &self.sh, &self.params, &mut saved, &mut img);
            let pixels =
                saved.frame.triangle.iter().zip(ids).zip(img.data.iter().zip(&reference.data));
            for ((&t, &r), (c, want)) in pixels {
                let face = match (t, r) {
                    (EMPTY, EMPTY) => continue,
                    (EMPTY, r) => nearest[r as usize],
                    (t, _) => micro.faces[t as usize],
                };
                if let Some(x) = errors.get_mut(face as usize) {
                    *x += f64::from((*c - *want).abs().element_sum());
                }
            }
        }
        errors
    }
}

/// The geometric criterion: per base face, the area-weighted mean distance
/// of its micro-surface to the original (at the same points at every
/// level), plus the area-weighted distances of the original's face centroids
/// whose closest micro-mesh point lies on it (the two sides of the Chamfer
/// distance, L1).
pub struct Chamfer {
    surface: Surface,
    samples: Vec<(Vec3, f32)>,
}

impl Chamfer {
    /// Points per base face of the micro-mesh → original side (a level-4
    /// grid's sub-triangle centroids).
    pub const SAMPLES_PER_FACE: u32 = 256;

    /// The criterion of `original`.
    #[must_use]
    pub fn new(original: &TriMesh) -> Self {
        let samples = original
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| original.positions[i as usize]);
                ((a + b + c) / 3.0, 0.5 * (b - a).cross(c - a).length())
            })
            .filter(|(p, w)| p.is_finite() && w.is_finite() && *w > 0.0)
            .collect();
        Self { surface: Surface::new(original), samples }
    }
}

impl Criterion for Chamfer {
    fn name(&self) -> &'static str {
        "chamfer"
    }

    /// The original's area (a distance of 1 everywhere).
    fn scale(&self) -> f64 {
        self.samples.iter().map(|&(_, w)| f64::from(w)).sum::<f64>().max(f64::MIN_POSITIVE)
    }

    fn face_errors(&self, micro: &Tessellated<'_>) -> Vec<f64> {
        let mesh = micro.mesh;
        // Micro-mesh → original, at the same points whatever the level:
        // each face is sampled at the sub-triangle centroids of its level-4
        // grid (a micro-triangle of level ℓ < 4 at its own grid of
        // resolution 2^(4 − ℓ), which nests), so a face whose surface does
        // not change between levels keeps its error.
        let mut per_face = vec![0u32; micro.base_faces];
        for &f in micro.faces {
            per_face[f as usize] += 1;
        }
        let forward: Vec<(u32, f64)> = mesh
            .triangles
            .par_iter()
            .enumerate()
            .map_init(Scratch::default, |scratch, (t, tri)| {
                let f = micro.faces[t];
                let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
                let area = 0.5 * f64::from((b - a).cross(c - a).length());
                let mut s = 0u32;
                while (per_face[f as usize] << (2 * s)) < Self::SAMPLES_PER_FACE {
                    s += 1;
                }
                let m = 1u32 << s;
                let mut sum = 0.0f64;
                let mut add = |x: f32, y: f32| {
                    let p = a + (b - a) * x + (c - a) * y;
                    sum += self
                        .surface
                        .closest_point(p, scratch)
                        .map_or(0.0, |h| f64::from(h.distance_squared.sqrt()));
                };
                let inv = 1.0 / m as f32;
                for i in 0..m {
                    for j in 0..m - i {
                        add((i as f32 + 1.0 / 3.0) * inv, (j as f32 + 1.0 / 3.0) * inv);
                        if i + j + 1 < m {
                            add((i as f32 + 2.0 / 3.0) * inv, (j as f32 + 2.0 / 3.0) * inv);
                        }
                    }
                }
                (f, area * sum / f64::from(m * m))
            })
            .collect();
        // Original → micro-mesh.
        let onto = Surface::new(mesh);
        let backward: Vec<(u32, f64)> = self
            .samples
            .par_iter()
            .map_init(Scratch::default, |scratch, &(p, w)| {
                onto.closest_point(p, scratch).map_or((u32::MAX, 0.0), |h| {
                    (
                        micro.faces[h.face as usize],
                        f64::from(w) * f64::from(h.distance_squared.sqrt()),
                    )
                })
            })
            .collect();
        let mut errors = vec![0.0f64; micro.base_faces];
        for (f, e) in forward.into_iter().chain(backward) {
            if let Some(x) = errors.get_mut(f as usize) {
                *x += e;
            }
        }
        errors
    }
}

/// No adaptation: a face's error is the inverse of its micro-triangle
/// count, so every face gains the same (¾) from a level.
#[derive(Clone, Copy, Debug, Default)]
pub struct Uniform;

impl Criterion for Uniform {
    fn name(&self) -> &'static str {
        "uniform"
    }

    fn scale(&self) -> f64 {
        1.0
    }

    fn face_errors(&self, micro: &Tessellated<'_>) -> Vec<f64> {
        let mut count = vec![0u32; micro.base_faces];
        for &f in micro.faces {
            count[f as usize] += 1;
        }
        count.into_iter().map(|c| if c == 0 { 0.0 } else { 1.0 / f64::from(c) }).collect()
    }
}
