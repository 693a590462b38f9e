//! The differentiable renderer: hard rasterization, vertex normals computed
//! from the positions (not detached), SH shading, nvdiffrast's analytic
//! antialiasing (Laine et al. 2020, *Modular Primitives for
//! High-Performance Differentiable Rendering*), and the backward pass of all
//! of it to vertex positions, in one file sharing [`RenderSaved`].
//!
//! Antialiasing: for every pair of horizontally or vertically adjacent
//! pixels whose triangle ids differ, the nearer triangle's edges are
//! examined; an edge counts if it is a silhouette (no triangle on the other
//! side, or the other triangle folds behind: the two triangles turn opposite
//! ways on screen, by the sign of the rasterizer's fixed-point area, taking
//! their windings of the shared edge into account; a triangle of no area
//! or with an undrawable corner has silhouette edges only), runs more
//! across the pair than along it, and crosses the segment between the two
//! pixel centres at a fraction `f ∈ [−1/16, 1 + 1/16]` (clamped to [0, 1])
//! from the covered pixel. The covered pixel then blends towards the other
//! by `0.5 − f` when `f < 0.5`, or the other pixel towards it by `f − 0.5`.
//! This makes the image continuous in the vertex positions and gives
//! silhouette and occlusion gradients; position gradients are zero where
//! `f` was clamped.
//!
//! At the outline (the other pixel empty) of a mesh whose triangles are
//! smaller than a pixel, the covered pixel's triangle rarely has a
//! silhouette edge: the outline runs through the slivers of the rim, which
//! cover no pixel centre (about 15 records for a million-triangle sphere's
//! 1500 outline pairs). There the blend walks the surface from the covered
//! pixel's triangle towards the empty pixel, across the edge where the line
//! through the two centres leaves each triangle, until that edge is a
//! silhouette, and blends with that edge's crossing under the same rules.
//!
//! Determinism: the backward pass computes one gradient record per pixel in
//! parallel, then every vertex sums the records of the pixels it shades in
//! pixel order (threads split the vertices, not the pixels), so results are
//! bit-identical for any thread count. Its buffers are caller-owned
//! ([`BackwardScratch`]) and the forward pass's inputs are kept in
//! [`RenderSaved`], so the backward pass takes none of them again.

use crate::lanes::{F8, LANES, V8};
use crate::occlusion::{ClusterBounds, Facings, Occluders};
use crate::raster::{Cull, EMPTY, EdgeMesh, Frame, Projected, RasterTimes, Rasterizer, project};
use crate::sh::Sh9;
use glam::{Mat4, Vec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use umesh_core::{Camera, EdgeTopology, Lists, TriMesh};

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
    pixel_mean(image, reference, grad, 1.0, |d| {
        (d.abs().element_sum(), Vec3::new(sign(d.x), sign(d.y), sign(d.z)))
    })
}

/// Mean squared difference over pixels and channels (what PSNR measures),
/// and its gradient with respect to `image` written into `grad`.
///
/// # Panics
/// When the sizes differ.
pub fn l2_loss(image: &Image, reference: &Image, grad: &mut Vec<Vec3>) -> f64 {
    pixel_mean(image, reference, grad, 2.0, |d| (d.length_squared(), d))
}

/// Pixels per part of [`pixel_mean`]'s sum: a fixed size, so that the sum
/// does not depend on the thread count.
const LOSS_PART: usize = 4096;

/// The mean over pixels and channels of `f(image − reference).0`, and
/// `f(…).1 · k / n` per pixel into `grad` (`n` values in all). Parts of
/// [`LOSS_PART`] pixels are summed in parallel, each in pixel order, and
/// the parts' sums in part order: the same bits for any thread count.
fn pixel_mean(
    image: &Image,
    reference: &Image,
    grad: &mut Vec<Vec3>,
    k: f64,
    f: impl Fn(Vec3) -> (f32, Vec3) + Sync,
) -> f64 {
    assert_eq!(image.data.len(), reference.data.len(), "image sizes");
    let n = (image.data.len() * 3) as f64;
    grad.resize(image.data.len(), Vec3::ZERO);
    let scale = (k / n) as f32;
    let parts: Vec<f64> = grad
        .par_chunks_mut(LOSS_PART)
        .zip(image.data.par_chunks(LOSS_PART).zip(reference.data.par_chunks(LOSS_PART)))
        .map(|(grad, (image, reference))| {
            let mut sum = 0.0f64;
            for ((g, a), b) in grad.iter_mut().zip(image).zip(reference) {
                let (loss, slope) = f(*a - *b);
                sum += f64::from(loss);
                *g = slope * scale;
            }
            sum
        })
        .collect();
    parts.iter().sum::<f64>() / n
}

/// `∂loss/∂image` at the forward pass's internal resolution: each output
/// pixel's gradient spread over its 2 × 2 samples when supersampled (into
/// `g`), `d_image` itself otherwise.
fn internal_gradient<'a>(
    saved: &RenderSaved,
    d_image: &'a [Vec3],
    g: &'a mut Vec<Vec3>,
) -> &'a [Vec3] {
    if !saved.params.supersample {
        return d_image;
    }
    let (w, h) = (saved.width as usize, saved.height as usize);
    let out_w = saved.params.width as usize;
    g.clear();
    g.extend((0..w * h).map(|i| d_image[(i / w / 2) * out_w + (i % w) / 2] * 0.25));
    g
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

/// The projection's backward: `∂/∂(x, y, w)` of a projected vertex to its
/// world position.
struct ProjectionBackward {
    m: Mat4,
    rows: Mat4,
    half: (f32, f32),
}

impl ProjectionBackward {
    fn new(m: &Mat4, w: usize, h: usize) -> Self {
        Self { m: *m, rows: m.transpose(), half: (w as f32 * 0.5, h as f32 * 0.5) }
    }

    /// (x, y, w) → clip → world.
    #[inline]
    fn grad(&self, p: Vec3, dp: Vec3) -> Vec3 {
        let ((hw, hh), rows) = (self.half, &self.rows);
        let c = self.m * p.extend(1.0);
        let iw = 1.0 / c.w;
        let dcx = hw * dp.x * iw;
        let dcy = -hh * dp.y * iw;
        let dcw = -hw * dp.x * c.x * iw * iw + hh * dp.y * c.y * iw * iw + dp.z;
        (rows.x_axis * dcx + rows.y_axis * dcy + rows.w_axis * dcw).truncate()
    }
}

/// `∂/∂s` of the vertex sums `s` from `∂/∂n` of the normals `n = s / |s|`.
fn normalization_backward(d_n: &[Vec3], sums: &[Vec3], normals: &[Vec3], d_s: &mut Vec<Vec3>) {
    d_s.resize(d_n.len(), Vec3::ZERO);
    d_s.par_iter_mut()
        .zip(d_n.par_iter())
        .zip(sums.par_iter())
        .zip(normals.par_iter())
        .with_min_len(4096)
        .for_each(|(((o, dn), s), n)| {
            let len = s.length();
            *o = if len > 0.0 { (*dn - *n * n.dot(*dn)) / len } else { Vec3::ZERO };
        });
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
/// normals) and, per triangle edge, the neighbouring triangle (for
/// silhouette tests).
#[derive(Clone, Debug)]
pub struct Renderer {
    vertex_count: usize,
    /// The faces incident to each vertex.
    incident: Lists,
    /// The triangles and the triangles across their edges (silhouette
    /// tests).
    mesh: EdgeMesh,
}

/// One row of the shading gradient, compiled for the CPU's instruction
/// set: the live pixels of row `y` in batches of [`LANES`].
struct ShadeGradRow<'a> {
    renderer: &'a Renderer,
    y: usize,
    w: usize,
    row: &'a mut [PixelGrad],
    g_shaded: &'a [Vec3],
    k: Vec3,
    sh: &'a Sh9,
    saved: &'a RenderSaved,
    /// The vertex normals the forward pass shaded with.
    normals: &'a [Vec3],
}

impl pulp::WithSimd for ShadeGradRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let ShadeGradRow { renderer, y, w, row, g_shaded, k, sh, saved, normals } = self;
        let frame = &saved.frame;
        let lanes = |batch: &[usize; LANES], n: usize, out: &mut [PixelGrad]| {
            renderer.shade_grad_lanes(batch, n, (w, y), g_shaded, (k, sh), (saved, normals), out);
        };
        let mut batch = [0usize; LANES];
        let (mut n, mut done) = (0, 0);
        for i in (y * w..(y + 1) * w).filter(|&i| live(frame, g_shaded, i)) {
            batch[n] = i;
            n += 1;
            if n == LANES {
                lanes(&batch, n, &mut row[done..]);
                (done, n) = (done + n, 0);
            }
        }
        if n > 0 {
            lanes(&batch, n, &mut row[done..]);
        }
    }
}

/// The inputs of the shading pass.
struct ShadePass<'a> {
    frame: &'a Frame,
    normals: &'a [Vec3],
    sh: &'a Sh9,
    k: Vec3,
    background: Vec3,
}

/// One row of the shading pass, starting at pixel `first`.
struct ShadeRow<'a> {
    pass: &'a ShadePass<'a>,
    first: usize,
    row: &'a mut [Vec3],
}

impl pulp::WithSimd for ShadeRow<'_> {
    type Output = ();

    /// Per pixel `k · E(normalize(b₀n₀ + b₁n₁ + b₂n₂))`, or the background:
    /// the operations of `Vec3` in the same order on lanes, so the same
    /// bits as one pixel at a time.
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let ShadeRow { pass, first, row } = self;
        let frame = pass.frame;
        for (g, out) in row.chunks_mut(LANES).enumerate() {
            let base = first + g * LANES;
            // Background only (nearly half the pixels of a framed mesh):
            // nothing to shade.
            if frame.triangle[base..base + out.len()].iter().all(|&t| t == EMPTY) {
                out.fill(pass.background);
                continue;
            }
            let mut c = [V8::default(); 3];
            let (mut b1, mut b2) = (F8::default(), F8::default());
            for i in 0..out.len() {
                let t = frame.triangle[base + i];
                if t != EMPTY {
                    for (k, v) in frame.corners[base + i].into_iter().enumerate() {
                        let n = pass.normals[v as usize];
                        (c[k].x.0[i], c[k].y.0[i], c[k].z.0[i]) = (n.x, n.y, n.z);
                    }
                    [b1.0[i], b2.0[i]] = frame.bary[base + i];
                }
            }
            let b0 = F8([1.0; LANES]) - b1 - b2;
            let m = c[0].scale(b0) + c[1].scale(b1) + c[2].scale(b2);
            let rcp = m.dot(m).sqrt().recip();
            // `normalize_or_zero`.
            let r = rcp.map(|r| if r.is_finite() && r > 0.0 { r } else { 0.0 });
            let unit = m.scale(r);
            let e = pass.sh.irradiance_lanes(unit);
            for (i, o) in out.iter_mut().enumerate() {
                *o = if frame.triangle[base + i] == EMPTY {
                    pass.background
                } else {
                    pass.k * Vec3::new(e.x.0[i], e.y.0[i], e.z.0[i])
                };
            }
        }
    }
}

/// `shaded` with the antialiasing blends of `records`, into `image`.
fn blend(shaded: &[Vec3], records: &[AaRecord], image: &mut Vec<Vec3>) {
    image.clear();
    image.extend_from_slice(shaded);
    for r in records {
        let (t, s) = (r.target as usize, r.source as usize);
        image[t] += (shaded[s] - shaded[t]) * r.alpha;
    }
}

/// Whether pixel `i` has a shading gradient: covered, with a colour
/// gradient.
#[inline(always)]
fn live(frame: &Frame, g_shaded: &[Vec3], i: usize) -> bool {
    frame.triangle[i] != EMPTY && g_shaded[i] != Vec3::ZERO
}

/// Of two pixels whose triangles differ, the covered pixel of the nearer
/// triangle and the other one (`None` when both are empty or the same
/// triangle covers both).
#[inline(always)]
fn nearer(frame: &Frame, p0: usize, p1: usize) -> Option<(usize, usize)> {
    let (t0, t1) = (frame.triangle[p0], frame.triangle[p1]);
    if t0 == t1 {
        return None;
    }
    match (t0 == EMPTY, t1 == EMPTY) {
        (true, true) => None,
        (false, true) => Some((p0, p1)),
        (true, false) => Some((p1, p0)),
        (false, false) => {
            Some(if frame.depth[p0] <= frame.depth[p1] { (p0, p1) } else { (p1, p0) })
        }
    }
}

/// The line through a pixel pair's two centres, in the pair's axes: `u`
/// along the pair, `v` across it.
struct PairLine {
    /// The covered pixel's centre along and across.
    cu: f32,
    cv: f32,
    /// From the covered pixel towards the other (±1).
    dir: f32,
    vertical: bool,
}

impl PairLine {
    /// The pair of pixel `(x, y)` (index `y · width + x`) and its right
    /// (or, `vertical`, lower) neighbour, whose covered pixel is `q` and
    /// other pixel `o`.
    fn new(width: usize, (q, o): (usize, usize), vertical: bool, (x, y): (usize, usize)) -> Self {
        let (qx, qy) = match (q == y * width + x, vertical) {
            (true, _) => (x, y),
            (false, false) => (x + 1, y),
            (false, true) => (x, y + 1),
        };
        let (qx, qy) = (qx as f32 + 0.5, qy as f32 + 0.5);
        let (cu, cv) = if vertical { (qy, qx) } else { (qx, qy) };
        Self { cu, cv, dir: if o > q { 1.0 } else { -1.0 }, vertical }
    }

    /// Where the edge `pa → pb` crosses the line, as the fraction `f` of
    /// the way from the covered pixel's centre to the other's, and whether
    /// the edge runs more across the pair than along it; `None` when it
    /// does not reach the line.
    #[inline]
    fn crossing(&self, pa: &Projected, pb: &Projected) -> Option<(f32, bool)> {
        let (au, av, bu, bv) =
            if self.vertical { (pa.y, pa.x, pb.y, pb.x) } else { (pa.x, pa.y, pb.x, pb.y) };
        let (du, dv) = (bu - au, bv - av);
        if dv == 0.0 {
            return None;
        }
        let s = (self.cv - av) / dv;
        if !(0.0..=1.0).contains(&s) {
            return None;
        }
        Some(((au + s * du - self.cu) * self.dir, dv.abs() >= du.abs()))
    }

    /// The blend of the pair `(q, o)` with the silhouette edge `a → b`
    /// crossing at `f` ([`PairLine::crossing`]), if the edge runs more
    /// across the pair than along it and `f` is within [`REACH`] of the
    /// segment between the two centres.
    fn record(
        &self,
        pair: (usize, usize),
        (f, steep): (f32, bool),
        edge: (u32, u32),
    ) -> Option<AaRecord> {
        (steep && (-REACH..=1.0 + REACH).contains(&f))
            .then(|| AaRecord::new(pair, f, edge, self.vertical, self.dir, self.cv))
    }
}

/// How far past the segment between a pair's two centres a silhouette
/// edge may cross and still blend the pair (clamped onto it).
const REACH: f32 = 1.0 / 16.0;

/// Triangles an outline walk crosses at most ([`Renderer::walk`]).
const WALK: usize = 64;

impl AaRecord {
    /// The blend of the pair `(q, o)` (`q` covered by the nearer triangle)
    /// whose silhouette edge `a → b` crosses the line through the two pixel
    /// centres at the fraction `f ∈ [−1/16, 1 + 1/16]` from `q` (clamped to
    /// [0, 1]): `q` blends towards `o` by `0.5 − f`, or `o` towards `q` by
    /// `f − 0.5`.
    fn new(
        (q, o): (usize, usize),
        f: f32,
        (a, b): (u32, u32),
        vertical: bool,
        dir: f32,
        centre: f32,
    ) -> Self {
        let fc = f.clamp(0.0, 1.0);
        let clamped = fc != f;
        let (target, source, alpha, df_sign) =
            if fc < 0.5 { (q, o, 0.5 - fc, -1.0) } else { (o, q, fc - 0.5, 1.0) };
        Self {
            target: target as u32,
            source: source as u32,
            alpha,
            a,
            b,
            df_sign: if clamped { 0.0 } else { df_sign },
            vertical,
            dir,
            centre,
        }
    }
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

/// One flag per vertex, set in parallel.
#[derive(Debug, Default)]
struct Flags(Vec<AtomicBool>);

impl Flags {
    /// `n` flags, all clear.
    fn reset(&mut self, n: usize) {
        self.0.truncate(n);
        self.0.par_iter().with_min_len(8192).for_each(|f| f.store(false, Ordering::Relaxed));
        self.0.resize_with(n, || AtomicBool::new(false));
    }
}

impl Clone for Flags {
    fn clone(&self) -> Self {
        Self(self.0.iter().map(|f| AtomicBool::new(f.load(Ordering::Relaxed))).collect())
    }
}

/// The gradient of each face's cross product `c = e₁ × e₂` (`e₁ = p₁ − p₀`,
/// `e₂ = p₂ − p₀`) with respect to its edges, from `G`, the sum of its
/// corners' `∂/∂s` (each vertex sum `s` holds `c` once): `∂/∂e₁ = e₂ × G`
/// and `∂/∂e₂ = G × e₁`, computed once per face and not once per corner.
/// A face with `G = 0` is not live and gives nothing.
#[derive(Clone, Debug, Default)]
struct FaceGrads {
    live: Vec<bool>,
    /// `[e₂ × G, G × e₁]`, written for the live faces only.
    parts: Vec<[Vec3; 2]>,
}

impl FaceGrads {
    fn compute(&mut self, triangles: &[[u32; 3]], positions: &[Vec3], d_s: &[Vec3]) {
        let n = triangles.len();
        self.live.resize(n, false);
        self.parts.resize(n, [Vec3::ZERO; 2]);
        self.live
            .par_chunks_mut(4096)
            .zip(self.parts.par_chunks_mut(4096))
            .zip(triangles.par_chunks(4096))
            .for_each(|((live, parts), tris)| {
                for ((l, d), t) in live.iter_mut().zip(parts).zip(tris) {
                    let g = d_s[t[0] as usize] + d_s[t[1] as usize] + d_s[t[2] as usize];
                    *l = g != Vec3::ZERO;
                    if *l {
                        let [p0, p1, p2] = t.map(|i| positions[i as usize]);
                        let (e1, e2) = (p1 - p0, p2 - p0);
                        *d = [e2.cross(g), g.cross(e1)];
                    }
                }
            });
    }
}

/// Vertices per chunk of the plain pass's normals.
const NORMALS_CHUNK: usize = 4096;

/// State of a forward pass for its backward pass.
#[derive(Clone, Debug, Default)]
pub struct RenderSaved {
    matrix: Mat4,
    /// Projected vertices at the internal resolution.
    pub projected: Vec<Projected>,
    /// Rasterizer output at the internal resolution.
    pub frame: Frame,
    rasterizer: Rasterizer,
    /// Which vertices shade a pixel.
    seen: Flags,
    /// Cross products of the faces around seen vertices (others are stale).
    face_cross: Vec<Vec3>,
    vertex_sum: Vec<Vec3>,
    normals: Vec<Vec3>,
    /// The vertices seen by the last plain pass, when `vertex_sum` and
    /// `normals` are zero everywhere else (`listed`): those of chunk `b`
    /// (of [`NORMALS_CHUNK`] vertices) at the start of its own region,
    /// `seen_counts[b]` of them.
    seen_list: Vec<u32>,
    seen_counts: Vec<u32>,
    listed: bool,
    /// How many vertices the last plain pass saw (`None` before the first).
    seen_count: Option<usize>,
    shaded: Vec<Vec3>,
    /// The antialiased image at the internal resolution (supersampling only).
    antialiased: Vec<Vec3>,
    records: Vec<AaRecord>,
    /// Per-row antialiasing records before they are joined (reused).
    row_records: Vec<Vec<AaRecord>>,
    width: u32,
    height: u32,
    /// The forward pass's inputs, so that the backward pass takes none.
    positions: Vec<Vec3>,
    sh: Option<Sh9>,
    params: RenderParams,
    triangle_count: usize,
    /// The [`Geometry`] it shaded with ([`Renderer::forward_prepared`]), by
    /// its generation; `None` after [`Renderer::forward`], which computes
    /// its own normals into `normals`.
    prepared: Option<u64>,
    times: ForwardTimes,
}

/// The positions of one pose and the vertex normals of every vertex
/// ([`Renderer::prepare`]): what the renders of several views of the same
/// positions share, so that the normals are computed, and differentiated
/// ([`Renderer::geometry_backward`]), once for all of them.
#[derive(Clone, Debug, Default)]
pub struct Geometry {
    positions: Vec<Vec3>,
    face_cross: Vec<Vec3>,
    vertex_sum: Vec<Vec3>,
    normals: Vec<Vec3>,
    /// The world boxes of the triangles' clusters, for the occlusion test.
    bounds: ClusterBounds,
    triangle_count: usize,
    /// Unique per [`Renderer::prepare`] call, so that a saved pass can be
    /// matched to the geometry it shaded with; `None` before the first.
    generation: Option<u64>,
}

impl Geometry {
    /// The positions prepared.
    #[must_use]
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// The unit vertex normals (zero at a vertex whose incident faces have
    /// no area).
    #[must_use]
    pub fn normals(&self) -> &[Vec3] {
        &self.normals
    }
}

/// The gradients of several views' losses summed by
/// [`Renderer::backward_prepared`] before [`Renderer::geometry_backward`]
/// takes them to the positions: per vertex, the part through each view's
/// projection (already in position space) and the part through the vertex
/// normals (still with respect to the normals).
#[derive(Clone, Debug, Default)]
pub struct GeometryGrad {
    projection: Vec<Vec3>,
    normals: Vec<Vec3>,
    generation: Option<u64>,
}

impl GeometryGrad {
    /// Empties the sums for the next batch of views of `geometry`.
    pub fn clear(&mut self, geometry: &Geometry) {
        let n = geometry.positions.len();
        for v in [&mut self.projection, &mut self.normals] {
            v.clear();
            v.resize(n, Vec3::ZERO);
        }
        self.generation = geometry.generation;
    }
}

/// The source of [`Geometry::generation`].
static GENERATION: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

impl RenderSaved {
    /// The stage times of the last [`Renderer::forward`] into this state.
    #[must_use]
    pub fn times(&self) -> ForwardTimes {
        self.times
    }

    /// How many triangles the last forward pass into this state skipped
    /// in its occlusion test ([`Rasterizer::skipped_triangles`]).
    #[must_use]
    pub fn skipped_triangles(&self) -> usize {
        self.rasterizer.skipped_triangles()
    }
}

/// Wall time of the stages of one [`Renderer::forward`] call (what the
/// `profile` example prints, for finding where the time goes).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForwardTimes {
    /// Projecting the vertices (and keeping the positions).
    pub project: Duration,
    /// The rasterizer's stages.
    pub raster: RasterTimes,
    /// The vertex normals of the vertices seen.
    pub normals: Duration,
    /// Shading every pixel.
    pub shade: Duration,
    /// The silhouettes' antialiasing records.
    pub antialias: Duration,
    /// Blending the records into the output image (and the supersampled
    /// image's reduction).
    pub blend: Duration,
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
    row_counts: Vec<usize>,
    pixels: Vec<PixelGrad>,
    d_n: Vec<Vec3>,
    d_proj: Vec<Vec3>,
    d_s: Vec<Vec3>,
    faces: FaceGrads,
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
    /// The saved pass shaded with a [`Geometry`]
    /// ([`Renderer::forward_prepared`]): its backward pass is
    /// [`Renderer::backward_prepared`].
    #[error("the saved state is a forward pass of a prepared geometry; use backward_prepared")]
    Prepared,
    /// The saved pass, the geometry and the gradient sums are not of the
    /// same [`Renderer::prepare`] call (or the sums were not cleared for it).
    #[error("the saved state, the geometry and the gradient sums are not of one prepared geometry")]
    OtherGeometry,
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
        let edges = EdgeMesh::with_topology(mesh, &topo);
        Self { vertex_count: n, incident: rings.faces, mesh: edges }
    }

    /// The triangles rendered.
    #[must_use]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.mesh.triangles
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
        self.forward_impl(positions, None, camera, sh, params, saved, out);
    }

    /// The positions and vertex normals of `positions`, for
    /// [`Renderer::forward_prepared`]: the normals of every vertex (where
    /// [`Renderer::forward`] computes those of the vertices it sees), with
    /// the same operations, so a vertex's normal has the same bits either
    /// way.
    ///
    /// # Panics
    /// When `positions` does not have one entry per vertex.
    pub fn prepare(&self, positions: &[Vec3], geometry: &mut Geometry) {
        assert_eq!(positions.len(), self.vertex_count, "one position per vertex");
        let Geometry { positions: kept, face_cross, vertex_sum, normals, bounds, .. } = geometry;
        kept.clear();
        kept.extend_from_slice(positions);
        self.vertex_normals(positions, |_| true, face_cross, vertex_sum, normals);
        self.mesh.bound_clusters(positions, bounds);
        geometry.triangle_count = self.mesh.triangles.len();
        geometry.generation = Some(GENERATION.fetch_add(1, Ordering::Relaxed));
    }

    /// [`Renderer::forward`] of the prepared positions: the same image, bit
    /// for bit, without computing normals. Views of one pose then share
    /// `geometry`; their backward passes are
    /// [`Renderer::backward_prepared`] and one
    /// [`Renderer::geometry_backward`].
    ///
    /// # Panics
    /// When `geometry` was not prepared by this renderer (or not at all).
    pub fn forward_prepared(
        &self,
        geometry: &Geometry,
        camera: &Camera,
        sh: &Sh9,
        params: &RenderParams,
        saved: &mut RenderSaved,
        out: &mut Image,
    ) {
        assert!(
            geometry.generation.is_some() && geometry.triangle_count == self.mesh.triangles.len(),
            "a geometry prepared by this renderer"
        );
        let positions = &geometry.positions;
        self.forward_impl(positions, Some(geometry), camera, sh, params, saved, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn forward_impl(
        &self,
        positions: &[Vec3],
        geometry: Option<&Geometry>,
        camera: &Camera,
        sh: &Sh9,
        params: &RenderParams,
        saved: &mut RenderSaved,
        out: &mut Image,
    ) {
        assert_eq!(positions.len(), self.vertex_count, "one position per vertex");
        let start = Instant::now();
        saved.prepared = geometry.and_then(|g| g.generation);
        saved.sh = Some(*sh);
        saved.params.clone_from(params);
        saved.triangle_count = self.mesh.triangles.len();
        let s = if params.supersample { 2 } else { 1 };
        let (w, h) = (params.width * s, params.height * s);
        saved.width = w;
        saved.height = h;
        saved.matrix = camera.view_projection(params.width as f32 / params.height as f32);
        // The positions are kept for the backward pass while they are read
        // for the projection (a prepared geometry keeps its own).
        saved.projected.resize(positions.len(), Projected::default());
        let (m, half) = (&saved.matrix, (w as f32 * 0.5, h as f32 * 0.5));
        if geometry.is_some() {
            saved.positions.clear();
            saved.projected.par_iter_mut().zip(positions.par_iter()).with_min_len(4096).for_each(
                |(o, p)| {
                    *o = project(*p, m, half);
                },
            );
        } else {
            saved.positions.resize(positions.len(), Vec3::ZERO);
            saved
                .positions
                .par_iter_mut()
                .zip(saved.projected.par_iter_mut())
                .zip(positions.par_iter())
                .with_min_len(4096)
                .for_each(|((kept, o), p)| {
                    *kept = *p;
                    *o = project(*p, m, half);
                });
        }
        let projected_at = Instant::now();
        // The rasterizer writes every pixel: sizes only, no clearing.
        saved.frame.resize(w, h);
        let (pv, frame) = (&saved.projected, &mut saved.frame);
        if let (true, Some(g)) = (params.antialias, geometry) {
            // The prepared pose's clusters bound what each view can skip.
            let occluders = Occluders { bounds: &g.bounds, matrix: &saved.matrix };
            saved.rasterizer.rasterize_occluded(pv, &self.mesh, occluders, Cull::None, frame);
        } else if params.antialias {
            saved.rasterizer.rasterize_with_silhouettes(pv, &self.mesh, Cull::None, frame);
        } else {
            saved.rasterizer.rasterize_into(pv, &self.mesh.triangles, Cull::None, frame);
        }
        let rasterized_at = Instant::now();
        if geometry.is_none() {
            self.normals(positions, saved);
        }
        let normals_at = Instant::now();
        self.shade(sh, params, geometry.map(|g| &g.normals[..]), saved);
        let shaded_at = Instant::now();
        saved.records.clear();
        if params.antialias {
            self.antialias(saved);
        }
        let antialiased_at = Instant::now();
        // The shaded image with the antialiasing blends, straight into `out`
        // at the output resolution.
        out.width = params.width;
        out.height = params.height;
        if s == 1 {
            blend(&saved.shaded, &saved.records, &mut out.data);
        } else {
            blend(&saved.shaded, &saved.records, &mut saved.antialiased);
            out.data.resize((params.width * params.height) as usize, Vec3::ZERO);
            let src = &saved.antialiased;
            out.data.par_chunks_mut(params.width as usize).enumerate().for_each(|(y, row)| {
                for (x, o) in row.iter_mut().enumerate() {
                    let i = 2 * y * w as usize + 2 * x;
                    *o = (src[i] + src[i + 1] + src[i + w as usize] + src[i + w as usize + 1])
                        * 0.25;
                }
            });
        }
        saved.times = ForwardTimes {
            project: projected_at - start,
            raster: saved.rasterizer.times(),
            normals: normals_at - rasterized_at,
            shade: shaded_at - normals_at,
            antialias: antialiased_at - shaded_at,
            blend: antialiased_at.elapsed(),
        };
    }

    /// Vertex normals (area-weighted sums of the incident faces' cross
    /// products, normalized) of the vertices that shade a pixel: the corners
    /// of every triangle in the frame. Every other vertex gets a zero sum and
    /// normal, which is all that the shading and the backward pass read of
    /// it; the work follows what is seen, not the mesh size.
    fn normals(&self, positions: &[Vec3], saved: &mut RenderSaved) {
        let nv = self.vertex_count;
        saved.seen.reset(nv);
        let seen = &saved.seen.0;
        saved.frame.corners.par_iter().with_min_len(4096).for_each(|c| {
            if c[0] != EMPTY {
                for &i in c {
                    seen[i as usize].store(true, Ordering::Relaxed);
                }
            }
        });
        let was_listed = std::mem::take(&mut saved.listed);
        let (vertex_sum, normals) = (&mut saved.vertex_sum, &mut saved.normals);
        // The way the last pass's count of seen vertices calls for (the
        // same bits either way); a view usually sees what the last one saw.
        if saved.seen_count.is_some_and(|n| 4 * n >= nv) {
            let seen = |v: usize| seen[v].load(Ordering::Relaxed);
            let face_cross = &mut saved.face_cross;
            saved.seen_count =
                Some(self.vertex_normals(positions, seen, face_cross, vertex_sum, normals));
        } else {
            // A few seen vertices of many: each chunk of vertices zeroes
            // the entries its last list holds, lists its seen vertices in
            // the list's place (a chunk's region of `seen_list`), and each
            // of those sums its faces' cross products itself. The scan of
            // the flags runs on every thread, within the chunks.
            let reset = !was_listed
                || vertex_sum.len() != nv
                || normals.len() != nv
                || saved.seen_list.len() != nv;
            if reset {
                vertex_sum.clear();
                vertex_sum.resize(nv, Vec3::ZERO);
                normals.clear();
                normals.resize(nv, Vec3::ZERO);
                saved.seen_list.clear();
                saved.seen_list.resize(nv, 0);
            }
            saved.seen_counts.resize(nv.div_ceil(NORMALS_CHUNK), 0);
            let tris = &self.mesh.triangles;
            let count = vertex_sum
                .par_chunks_mut(NORMALS_CHUNK)
                .zip(normals.par_chunks_mut(NORMALS_CHUNK))
                .zip(saved.seen_list.par_chunks_mut(NORMALS_CHUNK))
                .zip(saved.seen_counts.par_iter_mut())
                .enumerate()
                .map(|(b, (((sums, units), list), count))| {
                    let lo = b * NORMALS_CHUNK;
                    if !reset {
                        for &v in &list[..*count as usize] {
                            sums[v as usize - lo] = Vec3::ZERO;
                            units[v as usize - lo] = Vec3::ZERO;
                        }
                    }
                    let mut n = 0;
                    for (i, (s, u)) in sums.iter_mut().zip(units.iter_mut()).enumerate() {
                        let v = lo + i;
                        if !seen[v].load(Ordering::Relaxed) {
                            continue;
                        }
                        // `vertex_normals`' sum, each face's cross product
                        // the same expression.
                        let sum: Vec3 = self
                            .incident
                            .of(v)
                            .iter()
                            .map(|&f| {
                                let [a, b, d] = tris[f as usize].map(|i| positions[i as usize]);
                                (b - a).cross(d - a)
                            })
                            .sum();
                        (*s, *u) = (sum, sum.normalize_or_zero());
                        list[n] = v as u32;
                        n += 1;
                    }
                    *count = n as u32;
                    n
                })
                .sum();
            saved.seen_count = Some(count);
            saved.listed = true;
        }
    }

    /// The vertex sums of the incident faces' cross products and their
    /// normalized vertex normals, of the vertices `wanted` (zero at every
    /// other), with each face's cross product computed once (not once per
    /// corner) for the faces around a wanted vertex, the only ones read.
    /// Plain and prepared passes both compute their normals here (or with
    /// the same sums, each wanted vertex's own: [`Renderer::normals`]), so a
    /// vertex's normal has the same bits in either. Returns how many
    /// vertices were wanted.
    fn vertex_normals(
        &self,
        positions: &[Vec3],
        wanted: impl Fn(usize) -> bool + Sync,
        face_cross: &mut Vec<Vec3>,
        vertex_sum: &mut Vec<Vec3>,
        normals: &mut Vec<Vec3>,
    ) -> usize {
        face_cross.resize(self.mesh.triangles.len(), Vec3::ZERO);
        face_cross.par_iter_mut().zip(self.mesh.triangles.par_iter()).with_min_len(4096).for_each(
            |(c, t)| {
                if t.iter().any(|&v| wanted(v as usize)) {
                    let [a, b, d] = t.map(|i| positions[i as usize]);
                    *c = (b - a).cross(d - a);
                }
            },
        );
        let face_cross = &*face_cross;
        vertex_sum.resize(self.vertex_count, Vec3::ZERO);
        normals.resize(self.vertex_count, Vec3::ZERO);
        vertex_sum
            .par_iter_mut()
            .zip(normals.par_iter_mut())
            .enumerate()
            .with_min_len(4096)
            .map(|(v, (s, n))| {
                if !wanted(v) {
                    (*s, *n) = (Vec3::ZERO, Vec3::ZERO);
                    return 0;
                }
                *s = self.incident.of(v).iter().map(|&f| face_cross[f as usize]).sum();
                *n = s.normalize_or_zero();
                1
            })
            .sum()
    }

    /// The shaded colour of every pixel, eight pixels at a time, compiled
    /// for the CPU's instruction set.
    fn shade(
        &self,
        sh: &Sh9,
        params: &RenderParams,
        prepared: Option<&[Vec3]>,
        saved: &mut RenderSaved,
    ) {
        let n = saved.frame.triangle.len();
        saved.shaded.resize(n, Vec3::ZERO);
        let w = saved.width as usize;
        let pass = ShadePass {
            frame: &saved.frame,
            normals: prepared.unwrap_or(&saved.normals),
            sh,
            k: params.albedo / std::f32::consts::PI,
            background: params.background,
        };
        let arch = pulp::Arch::new();
        saved.shaded.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
            arch.dispatch(ShadeRow { pass: &pass, first: y * w, row });
        });
    }

    fn antialias(&self, saved: &mut RenderSaved) {
        let (w, h) = (saved.width as usize, saved.height as usize);
        let frame = &saved.frame;
        let pv = &saved.projected;
        // Each covered pixel's silhouette edges, from the rasterizer: most
        // pixel pairs stop at a zero mask, before any corner is loaded.
        let sil = &frame.silhouette;
        let facing = saved.rasterizer.facings(&self.mesh.triangles);
        saved.row_records.resize_with(h, Vec::new);
        saved.row_records.par_iter_mut().enumerate().for_each(|(y, out)| {
            out.clear();
            // The record of a pair: a silhouette edge of the nearer pixel's
            // triangle that crosses it, or, at the outline (the other pixel
            // empty), the silhouette edge found by walking the surface
            // towards the empty pixel.
            let pair = |p0: usize, p1: usize, vertical: bool| {
                let (q, o) = nearer(frame, p0, p1)?;
                let pixel = (p0 % w, y);
                let direct = if sil[q] != 0 {
                    self.crossing(frame, pv, sil[q], (q, o), vertical, pixel)
                } else {
                    None
                };
                direct.or_else(|| {
                    (frame.triangle[o] == EMPTY)
                        .then(|| self.walk(frame, pv, facing, (q, o), vertical, pixel))
                        .flatten()
                })
            };
            // A pair needs a silhouette edge at one of its two pixels or
            // one covered pixel and one empty: the masks, one byte a pixel,
            // and the row's triangle ids pass over the rest.
            let row = &sil[y * w..][..w];
            let ids = &frame.triangle[y * w..][..w];
            let below = (y + 1 < h)
                .then(|| (&sil[(y + 1) * w..][..w], &frame.triangle[(y + 1) * w..][..w]));
            for x in 0..w {
                let i = y * w + x;
                let right = x + 1 < w
                    && (row[x] | row[x + 1] != 0 || (ids[x] == EMPTY) != (ids[x + 1] == EMPTY));
                let down = below.is_some_and(|(b, bi)| {
                    row[x] | b[x] != 0 || (ids[x] == EMPTY) != (bi[x] == EMPTY)
                });
                if right && let Some(r) = pair(i, i + 1, false) {
                    out.push(r);
                }
                if down && let Some(r) = pair(i, i + w, true) {
                    out.push(r);
                }
            }
        });
        saved.records.clear();
        for row in &saved.row_records[..h] {
            saved.records.extend_from_slice(row);
        }
    }

    /// The antialiasing record of an outline pair, whose covered pixel `q`
    /// shows a triangle without a silhouette edge across the pair and
    /// whose other pixel `o` is empty: at a million triangles the outline
    /// runs through triangles thinner than a pixel that cover no pixel
    /// centre. The walk goes from `q`'s triangle across the edge where the
    /// line through the two pixel centres leaves it (the farther of its
    /// two crossings; never back across the edge it came in by), triangle
    /// after triangle, until that edge is a silhouette (the record is then
    /// that edge's, if it runs more across the pair than along it and
    /// crosses within `[−1/16, 1 + 1/16]`) or the line is past `o`'s centre
    /// or [`WALK`] triangles were crossed (no record).
    #[allow(clippy::too_many_arguments)]
    #[cold]
    fn walk(
        &self,
        frame: &Frame,
        pv: &[Projected],
        facing: Facings<'_>,
        (q, o): (usize, usize),
        vertical: bool,
        (x, y): (usize, usize),
    ) -> Option<AaRecord> {
        let line = PairLine::new(frame.width as usize, (q, o), vertical, (x, y));
        let mut t = frame.triangle[q] as usize;
        let mut from = None;
        for _ in 0..WALK {
            let tri = self.mesh.triangles[t];
            // The edge where the line leaves the triangle (not the one it
            // came in by), and where.
            let mut exit: Option<(usize, f32, bool)> = None;
            for k in 0..3 {
                if from.is_some() && self.mesh.neighbour(t, k) == from {
                    continue;
                }
                let pb = pv[tri[(k + 1) % 3] as usize];
                let Some((f, steep)) = line.crossing(&pv[tri[k] as usize], &pb) else { continue };
                if exit.is_none_or(|(_, g, _)| f > g) {
                    exit = Some((k, f, steep));
                }
            }
            let (k, f, steep) = exit?;
            if f > 1.0 + REACH {
                return None;
            }
            if self.mesh.silhouette_edges(t, facing) & (1 << k) != 0 {
                return line.record((q, o), (f, steep), (tri[k], tri[(k + 1) % 3]));
            }
            from = Some(t);
            t = self.mesh.neighbour(t, k)?;
        }
        None
    }

    /// The antialiasing record of the pixel pair whose covered pixel of
    /// the nearer triangle is `q` and whose other pixel is `o`, if one of
    /// the silhouette edges in `mask` crosses between them.
    #[allow(clippy::too_many_arguments)]
    #[cold]
    fn crossing(
        &self,
        frame: &Frame,
        pv: &[Projected],
        mask: u8,
        (q, o): (usize, usize),
        vertical: bool,
        (x, y): (usize, usize),
    ) -> Option<AaRecord> {
        let line = PairLine::new(frame.width as usize, (q, o), vertical, (x, y));
        let tri = self.mesh.triangles[frame.triangle[q] as usize];
        let corners = [pv[tri[0] as usize], pv[tri[1] as usize], pv[tri[2] as usize]];
        (0..3).filter(|&k| mask & (1 << k) != 0).find_map(|k| {
            let crossing = line.crossing(&corners[k], &corners[(k + 1) % 3])?;
            line.record((q, o), crossing, (tri[k], tri[(k + 1) % 3]))
        })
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
        if saved.prepared.is_some() {
            return Err(BackwardError::Prepared);
        }
        self.view_backward(saved, &saved.normals, d_image, scratch, grad.len())?;
        let (w, h) = (saved.width as usize, saved.height as usize);
        let BackwardScratch { d_n, d_proj, d_s, faces, .. } = scratch;
        // Normals: ∂N → ∂s (normalization) → per-face G → positions. Only
        // vertices that shade a pixel have a normal gradient, so only faces
        // around them get anything.
        normalization_backward(d_n, &saved.vertex_sum, &saved.normals, d_s);
        faces.compute(&self.mesh.triangles, &saved.positions, d_s);
        let project = ProjectionBackward::new(&saved.matrix, w, h);
        let (positions, d_proj, faces) = (&saved.positions, &*d_proj, &*faces);
        grad.par_iter_mut().enumerate().with_min_len(2048).for_each(|(v, out)| {
            // The outline's edges can lie beyond the 1-ring of what is
            // seen (`Renderer::walk`); they have a projection gradient.
            let dp = d_proj[v];
            let acc = if dp != Vec3::ZERO { project.grad(positions[v], dp) } else { Vec3::ZERO };
            *out = self.add_face_grads(v, faces, acc);
        });
        Ok(())
    }

    /// The backward pass of one view of a prepared geometry
    /// ([`Renderer::forward_prepared`]): adds the gradient through this
    /// view's projection, and the gradient with respect to the shared
    /// vertex normals, to `sums` (cleared for `geometry` before the first
    /// view). [`Renderer::geometry_backward`] then takes the sums of all
    /// the views to the positions at once: together, the sum of what
    /// [`Renderer::backward`] gives for each view, to rounding.
    ///
    /// # Errors
    /// As [`Renderer::backward`], and [`BackwardError::OtherGeometry`] when
    /// `saved`, `geometry` and `sums` are not of one [`Renderer::prepare`]
    /// call; nothing is written then.
    pub fn backward_prepared(
        &self,
        saved: &RenderSaved,
        geometry: &Geometry,
        d_image: &[Vec3],
        scratch: &mut BackwardScratch,
        sums: &mut GeometryGrad,
    ) -> Result<(), BackwardError> {
        let generation = geometry.generation;
        if generation.is_none()
            || saved.prepared != generation
            || sums.generation != generation
            || geometry.positions.len() != self.vertex_count
        {
            return Err(BackwardError::OtherGeometry);
        }
        self.view_backward(saved, &geometry.normals, d_image, scratch, sums.projection.len())?;
        let (w, h) = (saved.width as usize, saved.height as usize);
        let project = ProjectionBackward::new(&saved.matrix, w, h);
        let (d_n, d_proj) = (&scratch.d_n, &scratch.d_proj);
        sums.projection
            .par_iter_mut()
            .zip(sums.normals.par_iter_mut())
            .enumerate()
            .with_min_len(4096)
            .for_each(|(v, (p, n))| {
                if d_proj[v] != Vec3::ZERO {
                    *p += project.grad(geometry.positions[v], d_proj[v]);
                }
                *n += d_n[v];
            });
        Ok(())
    }

    /// The gradient with respect to the positions of the views summed in
    /// `sums` by [`Renderer::backward_prepared`], into `grad`: their
    /// projection parts plus the normals' part, which goes through the
    /// normalization and the face cross products once for all the views.
    ///
    /// # Errors
    /// [`BackwardError::OtherGeometry`] when `sums` is not of `geometry`,
    /// [`BackwardError::OutputSize`] when `grad` is not one entry per
    /// vertex; nothing is written then.
    pub fn geometry_backward(
        &self,
        geometry: &Geometry,
        sums: &GeometryGrad,
        scratch: &mut BackwardScratch,
        grad: &mut [Vec3],
    ) -> Result<(), BackwardError> {
        let nv = self.vertex_count;
        if geometry.generation.is_none()
            || sums.generation != geometry.generation
            || geometry.triangle_count != self.mesh.triangles.len()
            || geometry.positions.len() != nv
        {
            return Err(BackwardError::OtherGeometry);
        }
        if grad.len() != nv {
            return Err(BackwardError::OutputSize { given: grad.len(), expected: nv });
        }
        let BackwardScratch { d_s, faces, .. } = scratch;
        normalization_backward(&sums.normals, &geometry.vertex_sum, &geometry.normals, d_s);
        faces.compute(&self.mesh.triangles, &geometry.positions, d_s);
        let faces = &*faces;
        grad.par_iter_mut().enumerate().with_min_len(2048).for_each(|(v, out)| {
            *out = self.add_face_grads(v, faces, sums.projection[v]);
        });
        Ok(())
    }

    /// What every backward pass does for one view: checks, the image
    /// gradient through the antialiasing and the shading, scattered into
    /// `scratch.d_n` (∂/∂ vertex normal) and `scratch.d_proj` (∂/∂(x, y, w)).
    fn view_backward(
        &self,
        saved: &RenderSaved,
        normals: &[Vec3],
        d_image: &[Vec3],
        scratch: &mut BackwardScratch,
        grad_len: usize,
    ) -> Result<(), BackwardError> {
        let nv = self.vertex_count;
        let Some(sh) = saved.sh.as_ref().filter(|_| {
            saved.triangle_count == self.mesh.triangles.len() && saved.projected.len() == nv
        }) else {
            return Err(BackwardError::NotThisRenderer {
                saved: saved.triangle_count,
                renderer: self.mesh.triangles.len(),
            });
        };
        let params = &saved.params;
        let expected = (params.width * params.height) as usize;
        if d_image.len() != expected {
            return Err(BackwardError::ImageSize { given: d_image.len(), expected });
        }
        if grad_len != nv {
            return Err(BackwardError::OutputSize { given: grad_len, expected: nv });
        }
        let (w, h) = (saved.width as usize, saved.height as usize);
        let BackwardScratch { g, g_shaded, row_counts, pixels, d_n, d_proj, .. } = scratch;
        // Gradient at the internal resolution.
        let g = internal_gradient(saved, d_image, g);
        // Antialiasing: colour gradients and edge-crossing gradients, in
        // record order.
        d_proj.clear();
        d_proj.resize(nv, Vec3::ZERO);
        antialias_backward(saved, g, g_shaded, d_proj);
        // Shading: one gradient record per live pixel (covered, with a
        // colour gradient), in pixel order, rows in parallel.
        let k = params.albedo / std::f32::consts::PI;
        let frame = &saved.frame;
        row_counts.clear();
        row_counts.par_extend(
            (0..h)
                .into_par_iter()
                .map(|y| (y * w..(y + 1) * w).filter(|&i| live(frame, g_shaded, i)).count()),
        );
        pixels.resize(row_counts.iter().sum(), PixelGrad::DEAD);
        let mut rows = Vec::with_capacity(h);
        let mut rest = &mut pixels[..];
        for &n in row_counts.iter() {
            let (row, tail) = rest.split_at_mut(n);
            rows.push(row);
            rest = tail;
        }
        let arch = pulp::Arch::new();
        rows.into_par_iter().enumerate().for_each(|(y, row)| {
            let pass = ShadeGradRow { renderer: self, y, w, row, g_shaded, k, sh, saved, normals };
            arch.dispatch(pass);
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
        Ok(())
    }

    /// `acc` plus vertex `v`'s part of the gradients of its incident
    /// faces' cross products ([`FaceGrads`]), face by face in incidence
    /// order.
    #[inline]
    fn add_face_grads(&self, v: usize, faces: &FaceGrads, mut acc: Vec3) -> Vec3 {
        for &f in self.incident.of(v) {
            let f = f as usize;
            if !faces.live[f] {
                continue;
            }
            let t = self.mesh.triangles[f];
            let [d1, d2] = faces.parts[f];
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
        acc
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
        let mut buffer = Vec::new();
        let g = internal_gradient(saved, d_image, &mut buffer);
        let mut d_proj = vec![Vec3::ZERO; self.vertex_count]; // (∂x, ∂y, ∂w)
        let mut g_shaded = Vec::new();
        antialias_backward(saved, g, &mut g_shaded, &mut d_proj);
        drop(buffer);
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
                            let tri = self.mesh.triangles[t as usize];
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
            .mesh
            .triangles
            .par_iter()
            .with_min_len(4096)
            .map(|t| d_s[t[0] as usize] + d_s[t[1] as usize] + d_s[t[2] as usize])
            .collect();
        // Each vertex's part of its faces' gradients, face by face.
        let project = ProjectionBackward::new(&saved.matrix, w, h);
        let tris = &self.mesh.triangles;
        grad.par_iter_mut().enumerate().with_min_len(2048).for_each(|(v, out)| {
            let dp = d_proj[v];
            let mut acc =
                if dp != Vec3::ZERO { project.grad(positions[v], dp) } else { Vec3::ZERO };
            for &f in self.incident.of(v) {
                let gf = g_face[f as usize];
                if gf == Vec3::ZERO {
                    continue;
                }
                let t = tris[f as usize];
                let [p0, p1, p2] = t.map(|i| positions[i as usize]);
                let (e1, e2) = (p1 - p0, p2 - p0);
                let (d1, d2) = (e2.cross(gf), gf.cross(e1));
                for (c, d) in t.into_iter().zip([-(d1 + d2), d1, d2]) {
                    if c == v as u32 {
                        acc += d;
                    }
                }
            }
            *out = acc;
        });
    }

    /// [`Renderer::shade_grad`] for the `n ≤ 8` live pixels `pixels[..n]`
    /// at once, written to `out[..n]`: the same formulas on eight lanes
    /// (lanes past `n` repeat the last pixel and are dropped).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn shade_grad_lanes(
        &self,
        pixels: &[usize; LANES],
        n: usize,
        (w, y): (usize, usize),
        g_shaded: &[Vec3],
        (k, sh): (Vec3, &Sh9),
        (saved, normals): (&RenderSaved, &[Vec3]),
        out: &mut [PixelGrad],
    ) {
        let frame = &saved.frame;
        let pr = &saved.projected;
        let mut tris = [[0u32; 3]; LANES];
        let mut b = [F8::default(); 3];
        let mut nv = [V8::default(); 3];
        let (mut vx, mut vy, mut iw) = ([F8::default(); 3], [F8::default(); 3], [F8::default(); 3]);
        let (mut px, mut py) = (F8::default(), F8::default());
        let mut d_e = V8::default();
        for l in 0..LANES {
            let i = pixels[l.min(n - 1)];
            let tri = frame.corners[i];
            tris[l] = tri;
            let [b1, b2] = frame.bary[i];
            (b[0].0[l], b[1].0[l], b[2].0[l]) = (1.0 - b1 - b2, b1, b2);
            for c in 0..3 {
                let nc = normals[tri[c] as usize];
                (nv[c].x.0[l], nv[c].y.0[l], nv[c].z.0[l]) = (nc.x, nc.y, nc.z);
                let q = pr[tri[c] as usize];
                (vx[c].0[l], vy[c].0[l], iw[c].0[l]) = (q.x, q.y, q.w);
            }
            (px.0[l], py.0[l]) = ((i - y * w) as f32 + 0.5, y as f32 + 0.5);
            let e = g_shaded[i] * k;
            (d_e.x.0[l], d_e.y.0[l], d_e.z.0[l]) = (e.x, e.y, e.z);
        }
        // `1 / w` on the lanes (the same bits as one by one).
        let iw = iw.map(F8::recip);
        // Normal: interpolate, normalize, SH.
        let nrm = [0, 1, 2].iter().fold(V8::default(), |acc, &c| acc + nv[c].scale(b[c]));
        let len = nrm.dot(nrm).sqrt();
        let inv_len = len.recip();
        let nh = nrm.scale(inv_len);
        let g_nh = sh.weighted_gradient_lanes(d_e, nh);
        let g_n = (g_nh - nh.scale(nh.dot(g_nh))).scale(inv_len);
        let g_b = [nv[0].dot(g_n), nv[1].dot(g_n), nv[2].dot(g_n)];
        // Perspective-correct barycentrics b = (λ/w) / Σ(λ/w) → λ and w.
        let dd = |ax: F8, ay: F8, bx: F8, by: F8, cx: F8, cy: F8| {
            (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        };
        let area = dd(vx[0], vy[0], vx[1], vy[1], vx[2], vy[2]);
        let inv_area = area.recip();
        let d_i = [
            dd(px, py, vx[1], vy[1], vx[2], vy[2]),
            dd(px, py, vx[2], vy[2], vx[0], vy[0]),
            dd(px, py, vx[0], vy[0], vx[1], vy[1]),
        ];
        let lam = d_i.map(|d| d * inv_area);
        let q = [lam[0] * iw[0], lam[1] * iw[1], lam[2] * iw[2]];
        let qs = q[0] + q[1] + q[2];
        let inv_qs = qs.recip();
        let mean = b[0] * g_b[0] + b[1] * g_b[1] + b[2] * g_b[2];
        let g_q = g_b.map(|g| (g - mean) * inv_qs);
        // λ_i = D_i / A, so ∂λ_i = (∂D_i − λ_i ∂A) / A.
        let g_l = [0, 1, 2].map(|i| g_q[i] * iw[i] * inv_area);
        let along = g_l[0] * lam[0] + g_l[1] * lam[1] + g_l[2] * lam[2];
        // ∂A/∂v_j = (y_{j+1} − y_{j+2}, x_{j+2} − x_{j+1}).
        let mut gx = [0, 1, 2].map(|j| -along * (vy[(j + 1) % 3] - vy[(j + 2) % 3]));
        let mut gy = [0, 1, 2].map(|j| -along * (vx[(j + 2) % 3] - vx[(j + 1) % 3]));
        for i in 0..3 {
            // D_i = D(p, v_{j1}, v_{j2}): ∂/∂v_{j1} = (v_{j2}.y − p.y, p.x − v_{j2}.x),
            // ∂/∂v_{j2} = (p.y − v_{j1}.y, v_{j1}.x − p.x).
            let (j1, j2) = ((i + 1) % 3, (i + 2) % 3);
            gx[j1] += g_l[i] * (vy[j2] - py);
            gy[j1] += g_l[i] * (px - vx[j2]);
            gx[j2] += g_l[i] * (py - vy[j1]);
            gy[j2] += g_l[i] * (vx[j1] - px);
        }
        let gw = [0, 1, 2].map(|j| -(g_q[j] * lam[j] * iw[j] * iw[j]));
        // Field by field into the record: a record built on the stack and
        // copied stalls on loading it whole after its scalar stores.
        for (l, o) in out.iter_mut().take(n).enumerate() {
            if len.0[l] == 0.0 || area.0[l] == 0.0 || qs.0[l] == 0.0 {
                *o = PixelGrad::DEAD;
                continue;
            }
            o.g_n = Vec3::new(g_n.x.0[l], g_n.y.0[l], g_n.z.0[l]);
            o.b = [b[0].0[l], b[1].0[l], b[2].0[l]];
            o.d_p[0] = Vec3::new(gx[0].0[l], gy[0].0[l], gw[0].0[l]);
            o.d_p[1] = Vec3::new(gx[1].0[l], gy[1].0[l], gw[1].0[l]);
            o.d_p[2] = Vec3::new(gx[2].0[l], gy[2].0[l], gw[2].0[l]);
            o.tri = tris[l];
        }
    }

    /// The gradient of one shaded pixel, or `None` where it has none
    /// (a zero normal or a degenerate projected triangle).
    #[inline]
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
        let tri = self.mesh.triangles[t as usize];
        let b = [1.0 - bary[0] - bary[1], bary[0], bary[1]];
        let normals = &saved.normals;
        let nv = [normals[tri[0] as usize], normals[tri[1] as usize], normals[tri[2] as usize]];
        let n = nv[0] * b[0] + nv[1] * b[1] + nv[2] * b[2];
        let len = n.length();
        if len == 0.0 {
            return None;
        }
        let inv_len = 1.0 / len;
        let nh = n * inv_len;
        let jac = sh.irradiance_gradient(nh);
        let d_e = gs * k;
        let g_nh = Vec3::new(d_e.dot(jac[0]), d_e.dot(jac[1]), d_e.dot(jac[2]));
        let g_n = (g_nh - nh * nh.dot(g_nh)) * inv_len;
        let g_b = [nv[0].dot(g_n), nv[1].dot(g_n), nv[2].dot(g_n)];
        // Perspective-correct barycentrics b = (λ/w) / Σ(λ/w) → λ and w.
        let pr = &saved.projected;
        let pv = [pr[tri[0] as usize], pr[tri[1] as usize], pr[tri[2] as usize]];
        let v2 = [(pv[0].x, pv[0].y), (pv[1].x, pv[1].y), (pv[2].x, pv[2].y)];
        let dd = |a: (f32, f32), bb: (f32, f32), c: (f32, f32)| {
            (bb.0 - a.0) * (c.1 - a.1) - (bb.1 - a.1) * (c.0 - a.0)
        };
        let area = dd(v2[0], v2[1], v2[2]);
        if area == 0.0 {
            return None;
        }
        let inv_area = 1.0 / area;
        let d_i = [dd(p, v2[1], v2[2]), dd(p, v2[2], v2[0]), dd(p, v2[0], v2[1])];
        let lam = [d_i[0] * inv_area, d_i[1] * inv_area, d_i[2] * inv_area];
        let iw = [1.0 / pv[0].w, 1.0 / pv[1].w, 1.0 / pv[2].w];
        let q = [lam[0] * iw[0], lam[1] * iw[1], lam[2] * iw[2]];
        let qs = q[0] + q[1] + q[2];
        if qs == 0.0 {
            return None;
        }
        let inv_qs = 1.0 / qs;
        let mean = b[0] * g_b[0] + b[1] * g_b[1] + b[2] * g_b[2];
        let g_q = [(g_b[0] - mean) * inv_qs, (g_b[1] - mean) * inv_qs, (g_b[2] - mean) * inv_qs];
        // λ_i = D_i / A, so ∂λ_i = (∂D_i − λ_i ∂A) / A.
        let g_l = [g_q[0] * iw[0] * inv_area, g_q[1] * iw[1] * inv_area, g_q[2] * iw[2] * inv_area];
        // ∂D(a, b, c) with respect to each of its points.
        let grad_d = |a: (f32, f32), bb: (f32, f32), c: (f32, f32)| {
            [(bb.1 - c.1, c.0 - bb.0), (c.1 - a.1, a.0 - c.0), (a.1 - bb.1, bb.0 - a.0)]
        };
        let ga = grad_d(v2[0], v2[1], v2[2]);
        let along_area = g_l[0] * lam[0] + g_l[1] * lam[1] + g_l[2] * lam[2];
        let mut g_xy = [
            (-along_area * ga[0].0, -along_area * ga[0].1),
            (-along_area * ga[1].0, -along_area * ga[1].1),
            (-along_area * ga[2].0, -along_area * ga[2].1),
        ];
        for i in 0..3 {
            // D_i = D(p, v_{i+1}, v_{i+2}).
            let (j1, j2) = ((i + 1) % 3, (i + 2) % 3);
            let gd = grad_d(p, v2[j1], v2[j2]);
            g_xy[j1].0 += g_l[i] * gd[1].0;
            g_xy[j1].1 += g_l[i] * gd[1].1;
            g_xy[j2].0 += g_l[i] * gd[2].0;
            g_xy[j2].1 += g_l[i] * gd[2].1;
        }
        let d_p =
            [0, 1, 2].map(|j| Vec3::new(g_xy[j].0, g_xy[j].1, -g_q[j] * lam[j] * iw[j] * iw[j]));
        Some(PixelGrad { g_n, b, d_p, tri })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{camera::DEFAULT_FOV, sample::icosphere};

    /// The lanes of the shading pass give the bits of the scalar formula
    /// `k · E(normalize(b₀n₀ + b₁n₁ + b₂n₂))`, pixel by pixel, background
    /// and partial last batches included (a width that is not a multiple
    /// of the lane count).
    #[test]
    fn shading_lanes_equal_the_scalar_formula() {
        let mesh = icosphere(6);
        let renderer = Renderer::new(&mesh);
        let camera = Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.3, DEFAULT_FOV);
        let sh = Sh9::default_environment();
        let params = RenderParams {
            width: 61,
            height: 37,
            albedo: Vec3::new(0.7, 0.5, 0.3),
            background: Vec3::new(0.1, 0.2, 0.3),
            ..Default::default()
        };
        let (mut saved, mut image) = (RenderSaved::default(), Image::default());
        renderer.forward(&mesh.positions, &camera, &sh, &params, &mut saved, &mut image);
        let k = params.albedo / std::f32::consts::PI;
        let mut covered = 0;
        for (i, got) in saved.shaded.iter().enumerate() {
            let t = saved.frame.triangle[i];
            let want = if t == EMPTY {
                params.background
            } else {
                covered += 1;
                let [b1, b2] = saved.frame.bary[i];
                let [n0, n1, n2] = mesh.triangles[t as usize].map(|v| saved.normals[v as usize]);
                let n = n0 * (1.0 - b1 - b2) + n1 * b1 + n2 * b2;
                k * sh.irradiance(n.normalize_or_zero())
            };
            assert_eq!(got.to_array().map(f32::to_bits), want.to_array().map(f32::to_bits), "{i}");
        }
        assert!(covered > 300 && covered < 61 * 37, "{covered}");
    }

    /// Both image losses' gradients match central differences, pixel by
    /// pixel and channel by channel.
    #[test]
    fn image_losses_match_finite_differences() {
        let data = |k: f32| -> Vec<Vec3> {
            (0..12)
                .map(|i| Vec3::new(0.1 * i as f32, k * (i as f32).sin(), 0.3 - 0.05 * i as f32))
                .collect()
        };
        let image = Image { width: 4, height: 3, data: data(0.5) };
        let reference = Image { width: 4, height: 3, data: data(0.7) };
        type Loss = fn(&Image, &Image, &mut Vec<Vec3>) -> f64;
        for loss in [l1_loss as Loss, l2_loss as Loss] {
            let mut grad = Vec::new();
            loss(&image, &reference, &mut grad);
            let h = 1e-3;
            for i in 0..12 {
                for c in 0..3 {
                    let at = |delta: f32| {
                        let mut moved = image.clone();
                        moved.data[i][c] += delta;
                        loss(&moved, &reference, &mut Vec::new())
                    };
                    let fd = (at(h) - at(-h)) / (2.0 * f64::from(h));
                    let an = f64::from(grad[i][c]);
                    assert!((fd - an).abs() <= 1e-3 * an.abs().max(1e-2), "{i} {c}: {fd} vs {an}");
                }
            }
        }
        assert!(l2_loss(&image, &image, &mut Vec::new()) == 0.0);
    }

    /// The losses' values and gradients have the same bits for any thread
    /// count, over images of several parts and a short last one, and the
    /// value is the mean of the per-pixel terms.
    #[test]
    fn image_losses_do_not_depend_on_the_thread_count() {
        let n = 3 * LOSS_PART + 1000;
        let pixel = |k: f32| {
            move |i: usize| {
                let t = i as f32 * 0.001;
                Vec3::new((t * k).sin(), (t * 1.3).cos() * k, (t * 0.7 + k).sin() * 0.5)
            }
        };
        let image = Image { width: n as u32, height: 1, data: (0..n).map(pixel(0.9)).collect() };
        let reference =
            Image { width: n as u32, height: 1, data: (0..n).map(pixel(1.1)).collect() };
        type Loss = fn(&Image, &Image, &mut Vec<Vec3>) -> f64;
        for loss in [l1_loss as Loss, l2_loss as Loss] {
            let runs: Vec<(u64, Vec<Vec3>)> = [1, 2, 5]
                .into_iter()
                .map(|threads| {
                    let pool =
                        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                    let mut grad = Vec::new();
                    let value = pool.install(|| loss(&image, &reference, &mut grad));
                    (value.to_bits(), grad)
                })
                .collect();
            assert!(runs.iter().all(|r| r == &runs[0]));
        }
        let sequential: f64 = image
            .data
            .iter()
            .zip(&reference.data)
            .map(|(a, b)| f64::from((*a - *b).abs().element_sum()))
            .sum::<f64>()
            / (3 * n) as f64;
        let value = l1_loss(&image, &reference, &mut Vec::new());
        assert!((value - sequential).abs() <= 1e-12 * sequential, "{value} vs {sequential}");
    }

    /// The plain pass's normals, by whichever way it sums them (a few
    /// seen vertices of many, or many, one view after another), are the
    /// prepared ones bit for bit at every seen vertex and zero elsewhere,
    /// and so are the images.
    #[test]
    fn plain_normals_either_way_are_the_prepared_ones() {
        let mesh = icosphere(24);
        let renderer = Renderer::new(&mesh);
        let sh = Sh9::default_environment();
        let mut geometry = Geometry::default();
        renderer.prepare(&mesh.positions, &mut geometry);
        let (mut saved, mut image) = (RenderSaved::default(), Image::default());
        let (mut prepared, mut expected) = (RenderSaved::default(), Image::default());
        let bits = |v: &[Vec3]| -> Vec<[u32; 3]> {
            v.iter().map(|p| p.to_array().map(f32::to_bits)).collect()
        };
        let mut ways = Vec::new();
        for (k, size) in [16, 16, 256, 256, 16, 24, 256, 16].into_iter().enumerate() {
            let dir = Vec3::new(0.3 + k as f32, 0.5, 1.0 - 0.4 * k as f32);
            let camera = Camera::framing(dir, 1.2, DEFAULT_FOV);
            let params = RenderParams { width: size, height: size, ..Default::default() };
            ways.push(saved.seen_count.map(|n| 4 * n >= mesh.vertex_count()));
            renderer.forward(&mesh.positions, &camera, &sh, &params, &mut saved, &mut image);
            renderer.forward_prepared(
                &geometry,
                &camera,
                &sh,
                &params,
                &mut prepared,
                &mut expected,
            );
            assert_eq!(bits(&image.data), bits(&expected.data), "view {k}");
            for v in 0..mesh.vertex_count() {
                if saved.seen.0[v].load(Ordering::Relaxed) {
                    assert_eq!(saved.normals[v].to_array(), geometry.normals[v].to_array());
                    assert_eq!(saved.vertex_sum[v].to_array(), geometry.vertex_sum[v].to_array());
                } else {
                    assert_eq!((saved.normals[v], saved.vertex_sum[v]), (Vec3::ZERO, Vec3::ZERO));
                }
            }
        }
        // Both ways ran, and one after the other.
        assert!(ways.contains(&Some(true)) && ways.contains(&Some(false)), "{ways:?}");
        assert!(ways.windows(2).any(|w| w == [Some(true), Some(false)]), "{ways:?}");
    }

    /// An icosphere of `frequency` with a cap of faces dropped (so that
    /// boundary edges show beside folds and interior edges), rendered by
    /// a camera framing `radius` from above at `size`.
    fn open_sphere_seen_from_above(
        frequency: u32,
        radius: f32,
        (width, height): (u32, u32),
    ) -> (Renderer, RenderSaved) {
        let mut mesh = icosphere(frequency);
        mesh.triangles
            .retain(|t| t.iter().map(|&v| mesh.positions[v as usize].y).sum::<f32>() < 1.5);
        let renderer = Renderer::new(&mesh);
        let camera = Camera::framing(Vec3::new(0.2, 1.0, 0.6), radius, DEFAULT_FOV);
        let params = RenderParams { width, height, ..Default::default() };
        let (mut saved, mut image) = (RenderSaved::default(), Image::default());
        renderer.forward(
            &mesh.positions,
            &camera,
            &Sh9::default_environment(),
            &params,
            &mut saved,
            &mut image,
        );
        (renderer, saved)
    }

    /// The lanes' silhouette masks equal the scalar test on a mesh with
    /// boundary edges, folds and interior edges.
    #[test]
    fn silhouette_lanes_equal_the_scalar_test() {
        let (renderer, saved) = open_sphere_seen_from_above(5, 1.2, (67, 45));
        let mut kinds = [0; 2];
        for (i, &t) in saved.frame.triangle.iter().enumerate() {
            let want = if t == EMPTY {
                0
            } else {
                renderer.mesh.silhouette_edges(
                    t as usize,
                    saved.rasterizer.facings(&renderer.mesh.triangles),
                )
            };
            assert_eq!(saved.frame.silhouette[i], want, "pixel {i}");
            if t != EMPTY {
                kinds[usize::from(want != 0)] += 1;
            }
        }
        assert!(kinds[0] > 100 && kinds[1] > 10, "{kinds:?}");
    }

    /// The antialiasing pass, which reads the frame only at pixel pairs
    /// where a mask has a silhouette edge, keeps the records of a scan of
    /// every pair, in the same order.
    #[test]
    fn antialiasing_records_equal_a_scan_of_every_pair() {
        // Odd sizes: the last column and row have no right or lower pair.
        let (renderer, saved) = open_sphere_seen_from_above(6, 1.1, (61, 47));
        let (w, h) = (saved.width as usize, saved.height as usize);
        let (frame, pv, sil) = (&saved.frame, &saved.projected, &saved.frame.silhouette);
        let mut every = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let pairs = [(x + 1 < w, i + 1, false), (y + 1 < h, i + w, true)];
                for (inside, j, vertical) in pairs {
                    if !inside {
                        continue;
                    }
                    let Some((q, o)) = nearer(frame, i, j) else { continue };
                    let direct = (sil[q] != 0)
                        .then(|| renderer.crossing(frame, pv, sil[q], (q, o), vertical, (x, y)))
                        .flatten();
                    let facing = saved.rasterizer.facings(&renderer.mesh.triangles);
                    let walked = || {
                        (frame.triangle[o] == EMPTY)
                            .then(|| renderer.walk(frame, pv, facing, (q, o), vertical, (x, y)))
                            .flatten()
                    };
                    if let Some(r) = direct.or_else(walked) {
                        every.push(r);
                    }
                }
            }
        }
        assert!(every.len() > 20, "{}", every.len());
        let key = |r: &AaRecord| (r.target, r.source, r.alpha.to_bits(), r.a, r.b, r.vertical);
        assert_eq!(
            saved.records.iter().map(key).collect::<Vec<_>>(),
            every.iter().map(key).collect::<Vec<_>>()
        );
    }
}
