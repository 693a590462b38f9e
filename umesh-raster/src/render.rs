//! The differentiable renderer: hard rasterization, vertex normals computed
//! from the positions (not detached), SH shading, nvdiffrast's analytic
//! antialiasing (Laine et al. 2020, *Modular Primitives for
//! High-Performance Differentiable Rendering*), and the backward pass of all
//! of it to vertex positions, in one file sharing [`RenderSaved`].
//!
//! Antialiasing: for every pair of horizontally or vertically adjacent
//! pixels whose triangle ids differ, the nearer triangle's edges are
//! examined; an edge counts if it is a silhouette (no triangle on the other
//! side, or the other triangle folds behind: both opposite vertices on the
//! same side of the edge on screen), runs more across the pair than along
//! it, and crosses the segment between the two pixel centres at a fraction
//! `f ∈ [−1/16, 1 + 1/16]` (clamped to [0, 1]) from the covered pixel. The
//! covered pixel then blends towards the other by `0.5 − f` when
//! `f < 0.5`, or the other pixel towards it by `f − 0.5`. This makes the
//! image continuous in the vertex positions and gives silhouette and
//! occlusion gradients; position gradients are zero where `f` was clamped.
//!
//! Determinism: the backward pass computes one gradient record per pixel in
//! parallel, then every vertex sums the records of the pixels it shades in
//! pixel order (threads split the vertices, not the pixels), so results are
//! bit-identical for any thread count. Its buffers are caller-owned
//! ([`BackwardScratch`]) and the forward pass's inputs are kept in
//! [`RenderSaved`], so the backward pass takes none of them again.

use crate::raster::{Cull, EMPTY, Frame, Projected, Rasterizer, project_into};
use crate::sh::Sh9;
use glam::{Mat4, Vec3};
use rayon::prelude::*;
use umesh_core::{Camera, EdgeTopology, NONE, TriMesh};

/// Options of a render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderParams {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Diffuse albedo (linear RGB).
    pub albedo: Vec3,
    /// Colour of empty pixels.
    pub background: Vec3,
    /// Antialias silhouettes (needed for visibility gradients).
    pub antialias: bool,
    /// Render at 2 × 2 the resolution and average (better gradients of
    /// sub-pixel triangles, 4× the work).
    pub supersample: bool,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            albedo: Vec3::splat(0.8),
            background: Vec3::ZERO,
            antialias: true,
            supersample: false,
        }
    }
}

/// A linear RGB image, row-major, row 0 at the top.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Image {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Pixels.
    pub data: Vec<Vec3>,
}

impl Image {
    /// A `width × height` image filled with `c`.
    #[must_use]
    pub fn filled(width: u32, height: u32, c: Vec3) -> Self {
        Self { width, height, data: vec![c; (width * height) as usize] }
    }
}

/// Mean absolute difference over pixels and channels, and its gradient
/// with respect to `image` written into `grad`.
///
/// # Panics
/// When the sizes differ.
pub fn l1_loss(image: &Image, reference: &Image, grad: &mut Vec<Vec3>) -> f64 {
    assert_eq!(image.data.len(), reference.data.len(), "image sizes");
    let n = (image.data.len() * 3) as f64;
    grad.resize(image.data.len(), Vec3::ZERO);
    let scale = (1.0 / n) as f32;
    let mut sum = 0.0f64;
    for ((g, a), b) in grad.iter_mut().zip(&image.data).zip(&reference.data) {
        let d = *a - *b;
        sum += f64::from(d.abs().element_sum());
        *g = Vec3::new(sign(d.x), sign(d.y), sign(d.z)) * scale;
    }
    sum / n
}

/// `∂loss/∂image` at the forward pass's internal resolution: each output
/// pixel's gradient spread over its 2 × 2 samples when supersampled.
fn internal_gradient(saved: &RenderSaved, d_image: &[Vec3], g: &mut Vec<Vec3>) {
    let (w, h) = (saved.width as usize, saved.height as usize);
    g.clear();
    if saved.params.supersample {
        let out_w = saved.params.width as usize;
        g.extend((0..w * h).map(|i| d_image[(i / w / 2) * out_w + (i % w) / 2] * 0.25));
    } else {
        g.extend_from_slice(d_image);
    }
}

/// The backward pass of the antialiasing blends, in record order: the
/// colour gradient `g_shaded` of the shaded image (before blending), and the
/// edge-crossing gradients added to `d_proj` (`∂/∂(x, y, w)` per vertex).
fn antialias_backward(
    saved: &RenderSaved,
    g: &[Vec3],
    g_shaded: &mut Vec<Vec3>,
    d_proj: &mut [Vec3],
) {
    g_shaded.clear();
    g_shaded.extend_from_slice(g);
    for r in &saved.records {
        let (t, s) = (r.target as usize, r.source as usize);
        let gt = g[t];
        g_shaded[s] += gt * r.alpha;
        g_shaded[t] -= gt * r.alpha;
        if r.df_sign != 0.0 {
            let d_alpha = gt.dot(saved.shaded[s] - saved.shaded[t]);
            let d_f = d_alpha * r.df_sign;
            let (pa, pb) = (saved.projected[r.a as usize], saved.projected[r.b as usize]);
            let (au, av, bu, bv) =
                if r.vertical { (pa.y, pa.x, pb.y, pb.x) } else { (pa.x, pa.y, pb.x, pb.y) };
            let (du, dv) = (bu - au, bv - av);
            let s_ = (r.centre - av) / dv;
            // f = dir · (au + s·du − c), s = (centre − av) / dv.
            let k = d_f * r.dir;
            let d_au = k * (1.0 - s_);
            let d_bu = k * s_;
            let d_av = k * du * (s_ - 1.0) / dv;
            let d_bv = -k * du * s_ / dv;
            let (ga, gb) = if r.vertical {
                (Vec3::new(d_av, d_au, 0.0), Vec3::new(d_bv, d_bu, 0.0))
            } else {
                (Vec3::new(d_au, d_av, 0.0), Vec3::new(d_bu, d_bv, 0.0))
            };
            d_proj[r.a as usize] += ga;
            d_proj[r.b as usize] += gb;
        }
    }
}

fn sign(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// What is built once per topology: incident faces per vertex (for the
/// normals) and, per triangle edge, the vertex opposite it in the
/// neighbouring triangle (for silhouette tests).
#[derive(Clone, Debug)]
pub struct Renderer {
    triangles: Vec<[u32; 3]>,
    vertex_count: usize,
    face_offsets: Vec<u32>,
    faces: Vec<u32>,
    wings: Vec<[u32; 3]>,
}

/// One antialiased pixel pair, kept for the backward pass.
#[derive(Clone, Copy, Debug)]
struct AaRecord {
    /// Pixel that was blended and the pixel it blended towards.
    target: u32,
    source: u32,
    /// Blend weight.
    alpha: f32,
    /// Edge endpoints.
    a: u32,
    b: u32,
    /// `+1` when `alpha = f − 0.5`, `−1` when `alpha = 0.5 − f`; 0 when `f`
    /// was clamped (no position gradient).
    df_sign: f32,
    /// Pair direction: false = horizontal (x varies), true = vertical.
    vertical: bool,
    /// Orientation of the pair from the covered pixel to the other (±1).
    dir: f32,
    /// Centre coordinate of the pair's row (horizontal) or column (vertical).
    centre: f32,
}

/// State of a forward pass for its backward pass.
#[derive(Clone, Debug, Default)]
pub struct RenderSaved {
    matrix: Mat4,
    /// Projected vertices at the internal resolution.
    pub projected: Vec<Projected>,
    /// Rasterizer output at the internal resolution.
    pub frame: Frame,
    rasterizer: Rasterizer,
    face_cross: Vec<Vec3>,
    vertex_sum: Vec<Vec3>,
    normals: Vec<Vec3>,
    shaded: Vec<Vec3>,
    antialiased: Vec<Vec3>,
    records: Vec<AaRecord>,
    width: u32,
    height: u32,
    /// The forward pass's inputs, so that the backward pass takes none.
    positions: Vec<Vec3>,
    sh: Option<Sh9>,
    params: RenderParams,
    triangle_count: usize,
}

/// The gradient of one shaded pixel: `∂/∂N` (before the barycentric
/// split) and `∂/∂(x, y, w)` of its triangle's three projected corners.
#[derive(Clone, Copy, Debug, Default)]
struct PixelGrad {
    g_n: Vec3,
    b: [f32; 3],
    d_p: [Vec3; 3],
    /// The triangle's corners (so the scatter reads records in order and
    /// nothing else); all `u32::MAX` for a pixel without gradient.
    tri: [u32; 3],
}

impl PixelGrad {
    const DEAD: Self =
        Self { g_n: Vec3::ZERO, b: [0.0; 3], d_p: [Vec3::ZERO; 3], tri: [u32::MAX; 3] };
}

/// Caller-owned buffers of [`Renderer::backward`], reused across calls:
/// after the first call at a given mesh and image size, a backward pass
/// allocates nothing that scales with the vertex or pixel count.
#[derive(Clone, Debug, Default)]
pub struct BackwardScratch {
    g: Vec<Vec3>,
    g_shaded: Vec<Vec3>,
    pixels: Vec<PixelGrad>,
    d_n: Vec<Vec3>,
    d_proj: Vec<Vec3>,
    d_s: Vec<Vec3>,
    g_face: Vec<Vec3>,
}

/// Why [`Renderer::backward`] refused to run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum BackwardError {
    /// The saved state is not a forward pass of this renderer.
    #[error(
        "the saved state is not from a forward pass of this renderer ({saved} triangles saved, {renderer} rendered)"
    )]
    NotThisRenderer {
        /// Triangles of the saved pass.
        saved: usize,
        /// Triangles of this renderer.
        renderer: usize,
    },
    /// The image gradient has the wrong size.
    #[error("the image gradient has {given} pixels; the forward pass rendered {expected}")]
    ImageSize {
        /// Pixels given.
        given: usize,
        /// Pixels rendered.
        expected: usize,
    },
    /// The output has the wrong length.
    #[error("the gradient output has {given} entries for {expected} vertices")]
    OutputSize {
        /// Entries given.
        given: usize,
        /// Vertices.
        expected: usize,
    },
}

impl Renderer {
    /// Precomputes the topology of `mesh` (positions are not used).
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertex_count();
        let topo = EdgeTopology::new(mesh);
        let rings = umesh_core::VertexRings::new(mesh, &topo);
        let mut wings = vec![[NONE; 3]; mesh.face_count()];
        for e in 0..topo.edge_count() {
            let hes = topo.half_edges(e);
            if let &[h0, h1] = hes {
                let opp = |h: u32| mesh.triangles[(h / 3) as usize][((h % 3 + 2) % 3) as usize];
                wings[(h0 / 3) as usize][(h0 % 3) as usize] = opp(h1);
                wings[(h1 / 3) as usize][(h1 % 3) as usize] = opp(h0);
            }
        }
        Self {
            triangles: mesh.triangles.clone(),
            vertex_count: n,
            face_offsets: rings.face_offsets,
            faces: rings.faces,
            wings,
        }
    }

    /// The triangles rendered.
    #[must_use]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Renders `positions` seen by `camera` under `sh` into `out`.
    ///
    /// # Panics
    /// When `positions` does not have one entry per vertex.
    pub fn forward(
        &self,
        positions: &[Vec3],
        camera: &Camera,
        sh: &Sh9,
        params: &RenderParams,
        saved: &mut RenderSaved,
        out: &mut Image,
    ) {
        assert_eq!(positions.len(), self.vertex_count, "one position per vertex");
        saved.positions.clear();
        saved.positions.extend_from_slice(positions);
        saved.sh = Some(*sh);
        saved.params.clone_from(params);
        saved.triangle_count = self.triangles.len();
        let s = if params.supersample { 2 } else { 1 };
        let (w, h) = (params.width * s, params.height * s);
        saved.width = w;
        saved.height = h;
        saved.matrix = camera.view_projection(params.width as f32 / params.height as f32);
        saved.projected.resize(positions.len(), Projected::default());
        project_into(positions, &saved.matrix, w, h, &mut saved.projected);
        saved.frame.reset(w, h);
        saved.rasterizer.rasterize_into(
            &saved.projected,
            &self.triangles,
            Cull::None,
            &mut saved.frame,
        );
        self.normals(positions, saved);
        self.shade(sh, params, saved);
        saved.antialiased.clone_from(&saved.shaded);
        saved.records.clear();
        if params.antialias {
            self.antialias(saved);
        }
        out.width = params.width;
        out.height = params.height;
        out.data.resize((params.width * params.height) as usize, Vec3::ZERO);
        if s == 1 {
            out.data.copy_from_slice(&saved.antialiased);
        } else {
            let src = &saved.antialiased;
            out.data.par_chunks_mut(params.width as usize).enumerate().for_each(|(y, row)| {
                for (x, o) in row.iter_mut().enumerate() {
                    let i = 2 * y * w as usize + 2 * x;
                    *o = (src[i] + src[i + 1] + src[i + w as usize] + src[i + w as usize + 1])
                        * 0.25;
                }
            });
        }
    }

    fn normals(&self, positions: &[Vec3], saved: &mut RenderSaved) {
        saved.face_cross.resize(self.triangles.len(), Vec3::ZERO);
        saved.face_cross.par_iter_mut().zip(self.triangles.par_iter()).with_min_len(4096).for_each(
            |(c, t)| {
                let [a, b, d] = t.map(|i| positions[i as usize]);
                *c = (b - a).cross(d - a);
            },
        );
        saved.vertex_sum.resize(self.vertex_count, Vec3::ZERO);
        saved.normals.resize(self.vertex_count, Vec3::ZERO);
        let cross = &saved.face_cross;
        saved
            .vertex_sum
            .par_iter_mut()
            .zip(saved.normals.par_iter_mut())
            .enumerate()
            .with_min_len(4096)
            .for_each(|(v, (s, n))| {
                let range = self.face_offsets[v] as usize..self.face_offsets[v + 1] as usize;
                *s = self.faces[range].iter().map(|&f| cross[f as usize]).sum();
                *n = s.normalize_or_zero();
            });
    }

    fn shade(&self, sh: &Sh9, params: &RenderParams, saved: &mut RenderSaved) {
        let n = saved.frame.triangle.len();
        saved.shaded.resize(n, Vec3::ZERO);
        let k = params.albedo / std::f32::consts::PI;
        let (frame, normals) = (&saved.frame, &saved.normals);
        saved.shaded.par_iter_mut().enumerate().with_min_len(1024).for_each(|(i, c)| {
            let t = frame.triangle[i];
            if t == EMPTY {
                *c = params.background;
                return;
            }
            let [b1, b2] = frame.bary[i];
            let tri = self.triangles[t as usize];
            let nrm = normals[tri[0] as usize] * (1.0 - b1 - b2)
                + normals[tri[1] as usize] * b1
                + normals[tri[2] as usize] * b2;
            *c = k * sh.irradiance(nrm.normalize_or_zero());
        });
    }

    fn antialias(&self, saved: &mut RenderSaved) {
        let (w, h) = (saved.width as usize, saved.height as usize);
        let frame = &saved.frame;
        let pv = &saved.projected;
        let records: Vec<Vec<AaRecord>> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut out = Vec::new();
                for x in 0..w {
                    let i = y * w + x;
                    if x + 1 < w
                        && frame.triangle[i] != frame.triangle[i + 1]
                        && let Some(r) = self.analyze(frame, pv, i, i + 1, false, w)
                    {
                        out.push(r);
                    }
                    if y + 1 < h
                        && frame.triangle[i] != frame.triangle[i + w]
                        && let Some(r) = self.analyze(frame, pv, i, i + w, true, w)
                    {
                        out.push(r);
                    }
                }
                out
            })
            .collect();
        saved.records = records.into_iter().flatten().collect();
        for r in &saved.records {
            let (t, s) = (r.target as usize, r.source as usize);
            saved.antialiased[t] += (saved.shaded[s] - saved.shaded[t]) * r.alpha;
        }
    }

    /// The antialiasing record of pixel pair (`p0`, `p1`), if a silhouette
    /// edge of the nearer triangle crosses between them.
    fn analyze(
        &self,
        frame: &Frame,
        pv: &[Projected],
        p0: usize,
        p1: usize,
        vertical: bool,
        w: usize,
    ) -> Option<AaRecord> {
        let (t0, t1) = (frame.triangle[p0], frame.triangle[p1]);
        // The covered pixel of the nearer triangle, and the other one.
        let (q, o) = match (t0 == EMPTY, t1 == EMPTY) {
            (true, true) => return None,
            (false, true) => (p0, p1),
            (true, false) => (p1, p0),
            (false, false) => {
                if frame.depth[p0] <= frame.depth[p1] {
                    (p0, p1)
                } else {
                    (p1, p0)
                }
            }
        };
        let t = frame.triangle[q] as usize;
        let tri = self.triangles[t];
        let (qx, qy) = ((q % w) as f32 + 0.5, (q / w) as f32 + 0.5);
        let dir = if o > q { 1.0 } else { -1.0 };
        for k in 0..3 {
            let (a, b, c) = (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]);
            let (pa, pb, pc) = (pv[a as usize], pv[b as usize], pv[c as usize]);
            let side = |p: &Projected| (pb.x - pa.x) * (p.y - pa.y) - (pb.y - pa.y) * (p.x - pa.x);
            let wing = self.wings[t][k];
            if wing != NONE && side(&pc) * side(&pv[wing as usize]) < 0.0 {
                continue; // Both sides face the same way: not a silhouette.
            }
            // Along-pair axis u, across axis v.
            let (au, av, bu, bv, cu, cv) = if vertical {
                (pa.y, pa.x, pb.y, pb.x, qy, qx)
            } else {
                (pa.x, pa.y, pb.x, pb.y, qx, qy)
            };
            let (du, dv) = (bu - au, bv - av);
            if dv.abs() < du.abs() || dv == 0.0 {
                continue;
            }
            let s = (cv - av) / dv;
            if !(0.0..=1.0).contains(&s) {
                continue;
            }
            let f = (au + s * du - cu) * dir;
            if !(-1.0 / 16.0..=1.0 + 1.0 / 16.0).contains(&f) {
                continue;
            }
            let fc = f.clamp(0.0, 1.0);
            let clamped = fc != f;
            let (target, source, alpha, df_sign) =
                if fc < 0.5 { (q, o, 0.5 - fc, -1.0) } else { (o, q, fc - 0.5, 1.0) };
            return Some(AaRecord {
                target: target as u32,
                source: source as u32,
                alpha,
                a,
                b,
                df_sign: if clamped { 0.0 } else { df_sign },
                vertical,
                dir,
                centre: cv,
            });
        }
        None
    }

    /// Writes `∂loss/∂positions` into `grad` given `∂loss/∂image` of the
    /// forward pass saved in `saved` (which holds that pass's positions,
    /// environment and options), using `scratch`'s buffers.
    ///
    /// Deterministic and independent of the thread count: every vertex sums
    /// its pixel contributions in pixel order (threads split the vertices,
    /// not the pixels).
    ///
    /// # Errors
    /// When `saved` is not a forward pass of this renderer, or the image
    /// gradient or the output have the wrong size; nothing is written then.
    pub fn backward(
        &self,
        saved: &RenderSaved,
        d_image: &[Vec3],
        scratch: &mut BackwardScratch,
        grad: &mut [Vec3],
    ) -> Result<(), BackwardError> {
        let nv = self.vertex_count;
        let Some(sh) = saved.sh.as_ref().filter(|_| {
            saved.triangle_count == self.triangles.len() && saved.positions.len() == nv
        }) else {
            return Err(BackwardError::NotThisRenderer {
                saved: saved.triangle_count,
                renderer: self.triangles.len(),
            });
        };
        let params = &saved.params;
        let expected = (params.width * params.height) as usize;
        if d_image.len() != expected {
            return Err(BackwardError::ImageSize { given: d_image.len(), expected });
        }
        if grad.len() != nv {
            return Err(BackwardError::OutputSize { given: grad.len(), expected: nv });
        }
        let (w, h) = (saved.width as usize, saved.height as usize);
        let BackwardScratch { g, g_shaded, pixels, d_n, d_proj, d_s, g_face } = scratch;
        // Gradient at the internal resolution.
        internal_gradient(saved, d_image, g);
        // Antialiasing: colour gradients and edge-crossing gradients, in
        // record order.
        d_proj.clear();
        d_proj.resize(nv, Vec3::ZERO);
        antialias_backward(saved, g, g_shaded, d_proj);
        // Shading: one gradient record per pixel, in parallel.
        let k = params.albedo / std::f32::consts::PI;
        let frame = &saved.frame;
        pixels.resize(w * h, PixelGrad::DEAD);
        pixels.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let i = y * w + x;
                let t = frame.triangle[i];
                let gs = g_shaded[i];
                *out = if t == EMPTY || gs == Vec3::ZERO {
                    PixelGrad::DEAD
                } else {
                    let p = (x as f32 + 0.5, y as f32 + 0.5);
                    self.shade_grad(t, frame.bary[i], p, gs, k, sh, saved)
                        .unwrap_or(PixelGrad::DEAD)
                };
            }
        });
        // Scatter in pixel order; each thread owns a range of vertices.
        d_n.clear();
        d_n.resize(nv, Vec3::ZERO);
        let chunk = nv.div_ceil(rayon::current_num_threads().max(1)).max(4096);
        let pixels = &*pixels;
        d_n.par_chunks_mut(chunk).zip(d_proj.par_chunks_mut(chunk)).enumerate().for_each(
            |(c, (dn, dp))| {
                let lo = (c * chunk) as u32;
                let hi = lo + dn.len() as u32;
                for pg in pixels {
                    for j in 0..3 {
                        // Dead records hold u32::MAX, outside every range.
                        let v = pg.tri[j].wrapping_sub(lo);
                        if v < hi - lo {
                            dn[v as usize] += pg.g_n * pg.b[j];
                            dp[v as usize] += pg.d_p[j];
                        }
                    }
                }
            },
        );
        // Normals: ∂N → ∂s (normalization) → per-face G → positions.
        d_s.resize(nv, Vec3::ZERO);
        d_s.par_iter_mut()
            .zip(d_n.par_iter())
            .zip(saved.vertex_sum.par_iter())
            .zip(saved.normals.par_iter())
            .with_min_len(4096)
            .for_each(|(((o, dn), s), n)| {
                let len = s.length();
                *o = if len > 0.0 { (*dn - *n * n.dot(*dn)) / len } else { Vec3::ZERO };
            });
        g_face.resize(self.triangles.len(), Vec3::ZERO);
        let d_s = &*d_s;
        g_face
            .par_iter_mut()
            .zip(self.triangles.par_iter())
            .with_min_len(4096)
            .for_each(|(o, t)| *o = d_s[t[0] as usize] + d_s[t[1] as usize] + d_s[t[2] as usize]);
        self.positions_backward(&saved.positions, saved, d_proj, g_face, w, h, grad);
        Ok(())
    }

    /// Projection and face-normal backward, per vertex: `d_proj` holds
    /// `∂/∂(x, y, w)` and `g_face` the gradient of every face's cross
    /// product.
    fn positions_backward(
        &self,
        positions: &[Vec3],
        saved: &RenderSaved,
        d_proj: &[Vec3],
        g_face: &[Vec3],
        w: usize,
        h: usize,
        grad: &mut [Vec3],
    ) {
        let (hw, hh) = (w as f32 * 0.5, h as f32 * 0.5);
        let m = saved.matrix;
        grad.par_iter_mut().enumerate().with_min_len(2048).for_each(|(v, out)| {
            // Projection: (x, y, w) → clip → world.
            let dp = d_proj[v];
            let c = m * positions[v].extend(1.0);
            let iw = 1.0 / c.w;
            let dcx = hw * dp.x * iw;
            let dcy = -hh * dp.y * iw;
            let dcw = -hw * dp.x * c.x * iw * iw + hh * dp.y * c.y * iw * iw + dp.z;
            let rows = m.transpose();
            let mut acc = (rows.x_axis * dcx + rows.y_axis * dcy + rows.w_axis * dcw).truncate();
            // Normals: contributions of every incident face's cross product.
            let range = self.face_offsets[v] as usize..self.face_offsets[v + 1] as usize;
            for &f in &self.faces[range] {
                let t = self.triangles[f as usize];
                let gf = g_face[f as usize];
                let [p0, p1, p2] = t.map(|i| positions[i as usize]);
                let (e1, e2) = (p1 - p0, p2 - p0);
                let (d1, d2) = (e2.cross(gf), gf.cross(e1));
                if t[0] == v as u32 {
                    acc -= d1 + d2;
                }
                if t[1] == v as u32 {
                    acc += d1;
                }
                if t[2] == v as u32 {
                    acc += d2;
                }
            }
            *out = acc;
        });
    }

    /// The first implementation of [`Renderer::backward`], kept as the
    /// reference it is tested against: it takes the forward pass's inputs
    /// again, allocates per-thread vertex-sized buffers on every call, and
    /// its sums depend on the thread count.
    ///
    /// # Panics
    /// When the lengths do not match that forward pass.
    #[doc(hidden)]
    pub fn backward_reference(
        &self,
        positions: &[Vec3],
        sh: &Sh9,
        params: &RenderParams,
        saved: &RenderSaved,
        d_image: &[Vec3],
        grad: &mut [Vec3],
    ) {
        assert_eq!(grad.len(), self.vertex_count);
        assert_eq!(d_image.len(), (params.width * params.height) as usize, "gradient image size");
        let (w, h) = (saved.width as usize, saved.height as usize);
        // Gradient at the internal resolution, then antialiasing.
        let mut g = Vec::new();
        internal_gradient(saved, d_image, &mut g);
        let mut d_proj = vec![Vec3::ZERO; self.vertex_count]; // (∂x, ∂y, ∂w)
        let mut g_shaded = Vec::new();
        antialias_backward(saved, &g, &mut g_shaded, &mut d_proj);
        drop(g);
        // Shading: per-band accumulators of ∂N (vertex normals) and ∂(x, y, w).
        let bands = rayon::current_num_threads().max(1);
        let rows_per = h.div_ceil(bands);
        let k = params.albedo / std::f32::consts::PI;
        let frame = &saved.frame;
        let partial: Vec<(Vec<Vec3>, Vec<Vec3>)> = (0..bands)
            .into_par_iter()
            .map(|band| {
                let mut d_n = vec![Vec3::ZERO; self.vertex_count];
                let mut d_p = vec![Vec3::ZERO; self.vertex_count];
                for y in band * rows_per..((band + 1) * rows_per).min(h) {
                    for x in 0..w {
                        let i = y * w + x;
                        let t = frame.triangle[i];
                        let gs = g_shaded[i];
                        if t == EMPTY || gs == Vec3::ZERO {
                            continue;
                        }
                        let p = (x as f32 + 0.5, y as f32 + 0.5);
                        if let Some(pg) = self.shade_grad(t, frame.bary[i], p, gs, k, sh, saved) {
                            let tri = self.triangles[t as usize];
                            for c in 0..3 {
                                d_n[tri[c] as usize] += pg.g_n * pg.b[c];
                            }
                            for j in 0..3 {
                                d_p[tri[j] as usize] += pg.d_p[j];
                            }
                        }
                    }
                }
                (d_n, d_p)
            })
            .collect();
        let mut d_n = vec![Vec3::ZERO; self.vertex_count];
        for (pn, pp) in &partial {
            d_n.par_iter_mut().zip(pn.par_iter()).with_min_len(4096).for_each(|(a, b)| *a += *b);
            d_proj.par_iter_mut().zip(pp.par_iter()).with_min_len(4096).for_each(|(a, b)| *a += *b);
        }
        drop(partial);
        // Normals: ∂N → ∂s (normalization) → per-face G → positions.
        let d_s: Vec<Vec3> = d_n
            .par_iter()
            .zip(saved.vertex_sum.par_iter())
            .zip(saved.normals.par_iter())
            .with_min_len(4096)
            .map(|((dn, s), n)| {
                let len = s.length();
                if len > 0.0 { (*dn - *n * n.dot(*dn)) / len } else { Vec3::ZERO }
            })
            .collect();
        let g_face: Vec<Vec3> = self
            .triangles
            .par_iter()
            .with_min_len(4096)
            .map(|t| d_s[t[0] as usize] + d_s[t[1] as usize] + d_s[t[2] as usize])
            .collect();
        self.positions_backward(positions, saved, &d_proj, &g_face, w, h, grad);
    }

    /// The gradient of one shaded pixel, or `None` where it has none
    /// (a zero normal or a degenerate projected triangle).
    fn shade_grad(
        &self,
        t: u32,
        bary: [f32; 2],
        p: (f32, f32),
        gs: Vec3,
        k: Vec3,
        sh: &Sh9,
        saved: &RenderSaved,
    ) -> Option<PixelGrad> {
        let tri = self.triangles[t as usize];
        let b = [1.0 - bary[0] - bary[1], bary[0], bary[1]];
        let nv = tri.map(|i| saved.normals[i as usize]);
        let n = nv[0] * b[0] + nv[1] * b[1] + nv[2] * b[2];
        let len = n.length();
        if len == 0.0 {
            return None;
        }
        let nh = n / len;
        let (_, jac) = sh.irradiance_with_gradient(nh);
        let d_e = gs * k;
        let g_nh = Vec3::new(d_e.dot(jac[0]), d_e.dot(jac[1]), d_e.dot(jac[2]));
        let g_n = (g_nh - nh * nh.dot(g_nh)) / len;
        let mut g_b = [0f32; 3];
        for c in 0..3 {
            g_b[c] = nv[c].dot(g_n);
        }
        // Perspective-correct barycentrics b = (λ/w) / Σ(λ/w) → λ and w.
        let pv = tri.map(|i| saved.projected[i as usize]);
        let dd = |a: (f32, f32), bb: (f32, f32), c: (f32, f32)| {
            (bb.0 - a.0) * (c.1 - a.1) - (bb.1 - a.1) * (c.0 - a.0)
        };
        let v2 = pv.map(|q| (q.x, q.y));
        let area = dd(v2[0], v2[1], v2[2]);
        if area == 0.0 {
            return None;
        }
        let d_i = [dd(p, v2[1], v2[2]), dd(p, v2[2], v2[0]), dd(p, v2[0], v2[1])];
        let lam = d_i.map(|d| d / area);
        let q = [lam[0] / pv[0].w, lam[1] / pv[1].w, lam[2] / pv[2].w];
        let qs = q[0] + q[1] + q[2];
        if qs == 0.0 {
            return None;
        }
        let mean = b[0] * g_b[0] + b[1] * g_b[1] + b[2] * g_b[2];
        let g_q = [0, 1, 2].map(|j| (g_b[j] - mean) / qs);
        let g_lam = [0, 1, 2].map(|j| g_q[j] / pv[j].w);
        // ∂D(a, b, c) with respect to each of its points.
        let grad_d = |a: (f32, f32), bb: (f32, f32), c: (f32, f32)| {
            [(bb.1 - c.1, c.0 - bb.0), (c.1 - a.1, a.0 - c.0), (a.1 - bb.1, bb.0 - a.0)]
        };
        let ga = grad_d(v2[0], v2[1], v2[2]);
        let mut g_xy = [(0f32, 0f32); 3];
        for i in 0..3 {
            // D_i = D(p, v_{i+1}, v_{i+2}).
            let (j1, j2) = ((i + 1) % 3, (i + 2) % 3);
            let gd = grad_d(p, v2[j1], v2[j2]);
            for (j, gdj) in [(j1, gd[1]), (j2, gd[2])] {
                g_xy[j].0 += g_lam[i] * gdj.0 / area;
                g_xy[j].1 += g_lam[i] * gdj.1 / area;
            }
            for j in 0..3 {
                g_xy[j].0 -= g_lam[i] * d_i[i] * ga[j].0 / (area * area);
                g_xy[j].1 -= g_lam[i] * d_i[i] * ga[j].1 / (area * area);
            }
        }
        let mut d_p = [Vec3::ZERO; 3];
        for j in 0..3 {
            let g_w = -g_q[j] * lam[j] / (pv[j].w * pv[j].w);
            d_p[j] = Vec3::new(g_xy[j].0, g_xy[j].1, g_w);
        }
        Some(PixelGrad { g_n, b, d_p, tri })
    }
}
