//! The hard rasterizer: projection, fixed-point edge functions with a
//! top-left fill rule and a z-buffer, into a caller-owned [`Frame`]. The
//! parallel path rasterizes triangles in any order into 64-bit visibility
//! keys (depth, then triangle id) by an atomic minimum, then resolves each
//! pixel's winner once; it equals the single-threaded reference bit for bit.
//! At a million triangles on 512² most triangles cover one pixel centre or
//! none, so the setup and coverage of eight triangles at a time run on
//! lanes (exact in `i32` for triangles under 8 px), and only the larger
//! ones take the scalar setup, which covers each row's exact span of pixel
//! centres (an integer division per edge) and interpolates its depths on
//! lanes; triangles of a thousand pixels or more are drawn after their
//! chunk in bands of rows spread over the threads, and a small mesh's
//! chunks are shorter, so that a few large triangles no longer run on one
//! thread. The lanes and the resolve are compiled for AVX2 where the CPU
//! has it (the same operations, so the same bits).
//!
//! The triangle pass also keeps every triangle's [`Facing`] (the sign of
//! its fixed-point area). Given an [`EdgeMesh`] (each triangle's neighbours
//! across its edges), the resolve then writes each pixel's silhouette edges
//! (those whose neighbour turns the other way on screen, or that have
//! none) for the renderer's antialiasing: the neighbours are loaded beside
//! the winning triangle's corners, so that their cache misses overlap.
//!
//! Screen space: x to the right, y down, pixel `(x, y)` centred at
//! `(x + 0.5, y + 0.5)`. Vertices are snapped to 1/256 pixel; each edge
//! function is exact in `i64`, and a pixel centre exactly on an edge belongs
//! to the triangle for which that edge runs "downward" (or leftward when
//! horizontal) — the two triangles of a shared edge see it in opposite
//! directions, so exactly one of them owns it: no cracks, no double hits.
//! Triangles with a vertex at or behind the eye plane (`w ≤ 1e-6`) are
//! skipped (no near-plane clipping: cameras frame the mesh from outside).
//! A fragment's depth is held within its corners' depths, so that
//! [`Rasterizer::rasterize_occluded`] can skip whole clusters of
//! triangles behind nearer ones and still draw the same frame
//! ([`crate::occlusion`]).

use crate::lanes::LANES;
use crate::occlusion::{CLUSTER, Clusters, Facings, Occluders, Occlusion};
use glam::{Mat4, Vec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use umesh_core::{EdgeTopology, NONE, TriMesh};

/// Marker of an empty pixel in [`Frame::triangle`].
pub const EMPTY: u32 = u32::MAX;

const SUBPIXEL: f32 = 256.0;

/// A vertex after projection: pixel coordinates, NDC depth and clip `w`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Projected {
    /// Pixel x.
    pub x: f32,
    /// Pixel y (down).
    pub y: f32,
    /// NDC depth in [−1, 1].
    pub z: f32,
    /// Clip-space w (positive in front of the eye).
    pub w: f32,
}

/// Projects `positions` with the world → clip matrix `m` into a
/// `width × height` image.
///
/// # Panics
/// When the lengths differ.
pub fn project_into(positions: &[Vec3], m: &Mat4, width: u32, height: u32, out: &mut [Projected]) {
    assert_eq!(positions.len(), out.len());
    let half = (width as f32 * 0.5, height as f32 * 0.5);
    out.par_iter_mut().zip(positions.par_iter()).with_min_len(4096).for_each(|(o, p)| {
        *o = project(*p, m, half);
    });
}

/// One vertex of [`project_into`]; `half` is half the image size.
#[inline(always)]
pub(crate) fn project(p: Vec3, m: &Mat4, (hw, hh): (f32, f32)) -> Projected {
    let c = *m * p.extend(1.0);
    let inv = 1.0 / c.w;
    Projected { x: hw * (1.0 + c.x * inv), y: hh * (1.0 - c.y * inv), z: c.z * inv, w: c.w }
}

/// Which faces to skip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Cull {
    /// Rasterize both sides (default: open scans show their inside).
    #[default]
    None,
    /// Skip faces that are clockwise on screen (back faces of CCW meshes).
    Back,
}

/// Per-pixel rasterizer output, row-major, row 0 at the top.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Triangle id of each pixel, or [`EMPTY`].
    pub triangle: Vec<u32>,
    /// Perspective-correct barycentrics `(b1, b2)` of corners 1 and 2
    /// (`b0 = 1 − b1 − b2`).
    pub bary: Vec<[f32; 2]>,
    /// NDC depth (1 where empty).
    pub depth: Vec<f32>,
    /// The vertex indices of each pixel's triangle (`[EMPTY; 3]` where
    /// empty): what per-pixel passes read in pixel order instead of looking
    /// the triangle up.
    pub corners: Vec<[u32; 3]>,
    /// The silhouette edges of each pixel's triangle
    /// ([`EdgeMesh::silhouette_edges`]; 0 where empty, and everywhere
    /// unless the frame came from [`Rasterizer::rasterize_with_silhouettes`]).
    pub silhouette: Vec<u8>,
}

impl Frame {
    /// Resizes and clears the buffers (reusing their memory).
    pub fn reset(&mut self, width: u32, height: u32) {
        self.triangle.clear();
        self.bary.clear();
        self.depth.clear();
        self.corners.clear();
        self.silhouette.clear();
        self.resize(width, height);
    }

    /// Gives the buffers the size of a `width × height` frame without
    /// clearing what they hold: enough for [`Rasterizer::rasterize_into`],
    /// which writes every pixel.
    pub fn resize(&mut self, width: u32, height: u32) {
        let n = (width * height) as usize;
        self.width = width;
        self.height = height;
        self.triangle.resize(n, EMPTY);
        self.bary.resize(n, [0.0; 2]);
        self.depth.resize(n, 1.0);
        self.corners.resize(n, [EMPTY; 3]);
        self.silhouette.resize(n, 0);
    }
}

/// A triangle list with, per triangle edge `k` (corner `k` to `k + 1`),
/// the triangle on its other side: what decides which edges are
/// silhouettes on screen ([`Rasterizer::rasterize_with_silhouettes`]).
/// Built once per topology.
#[derive(Clone, Debug, Default)]
pub struct EdgeMesh {
    pub(crate) triangles: Vec<[u32; 3]>,
    /// Per triangle, its neighbours across its edges: a neighbour has
    /// [`EdgeMesh::SAME_WINDING`] set when it runs the edge in the same
    /// direction (an inconsistently oriented pair), or is [`NONE`] (a
    /// boundary or non-manifold edge).
    across: Vec<[u32; 3]>,
    /// The triangles in runs for the occlusion test.
    pub(crate) clusters: Clusters,
}

impl EdgeMesh {
    /// The flag of a neighbour that runs the shared edge in the same
    /// direction.
    const SAME_WINDING: u32 = 1 << 31;

    /// The triangles of `mesh` and their neighbours across its manifold
    /// edges.
    ///
    /// # Panics
    /// With 2³¹ triangles or more.
    #[must_use]
    pub fn new(mesh: &TriMesh) -> Self {
        Self::with_topology(mesh, &EdgeTopology::new(mesh))
    }

    /// [`EdgeMesh::new`] with `mesh`'s edges already built.
    ///
    /// # Panics
    /// With 2³¹ triangles or more, or when `topo` is not `mesh`'s.
    #[must_use]
    pub fn with_topology(mesh: &TriMesh, topo: &EdgeTopology) -> Self {
        assert!(
            mesh.face_count() < Self::SAME_WINDING as usize,
            "silhouettes take fewer than 2³¹ triangles, got {}",
            mesh.face_count()
        );
        let mut across = vec![[NONE; 3]; mesh.face_count()];
        for e in 0..topo.edge_count() {
            if let &[h0, h1] = topo.half_edges(e) {
                // Half-edge h is corner h % 3 → h % 3 + 1 of face h / 3.
                let from = |h: u32| mesh.triangles[(h / 3) as usize][(h % 3) as usize];
                let same = if from(h0) == from(h1) { Self::SAME_WINDING } else { 0 };
                across[(h0 / 3) as usize][(h0 % 3) as usize] = (h1 / 3) | same;
                across[(h1 / 3) as usize][(h1 % 3) as usize] = (h0 / 3) | same;
            }
        }
        let clusters = Clusters::new(&mesh.triangles);
        Self { triangles: mesh.triangles.clone(), across, clusters }
    }

    /// The triangle across edge `k` of triangle `t`, if any.
    #[must_use]
    pub fn neighbour(&self, t: usize, k: usize) -> Option<usize> {
        let n = self.across[t][k];
        (n != NONE).then_some((n & !Self::SAME_WINDING) as usize)
    }

    /// The triangles.
    #[must_use]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The silhouette edges of triangle `t` (bit `k` for edge `k`) under
    /// the `facing` of a [`Rasterizer`] call: an edge without a neighbour,
    /// or whose neighbour folds behind (the two turn opposite ways on
    /// screen, once their windings of the edge are taken into account), and
    /// every edge of a triangle with no area.
    #[must_use]
    pub fn silhouette_edges(&self, t: usize, facing: Facings<'_>) -> u8 {
        silhouette_mask(facing.get(t), self.across[t], facing)
    }
}

/// [`EdgeMesh::silhouette_edges`] of a triangle facing `own` with
/// neighbours `across`.
#[inline(always)]
fn silhouette_mask(own: Facing, across: [u32; 3], facing: Facings<'_>) -> u8 {
    let interior = |n: u32| {
        if n == NONE || own == Facing::None {
            return false;
        }
        let other = facing.get((n & !EdgeMesh::SAME_WINDING) as usize);
        other != Facing::None && ((own == other) == (n & EdgeMesh::SAME_WINDING == 0))
    };
    u8::from(!interior(across[0]))
        | u8::from(!interior(across[1])) << 1
        | u8::from(!interior(across[2])) << 2
}

/// Reusable rasterizer storage: the snapped vertices and one visibility key
/// per pixel. Between calls every key is empty (the resolve empties each key
/// it reads), so a call clears nothing.
#[derive(Debug, Default)]
pub struct Rasterizer {
    snapped: Vec<Snapped>,
    keys: Vec<AtomicU64>,
    /// The last call's [`Facing`] of every triangle.
    facing: Vec<Facing>,
    /// The last call's stage times.
    times: RasterTimes,
    /// The occlusion test's storage and its last call's decisions.
    occlusion: Occlusion,
    /// A call began and did not finish (it panicked): the keys may hold
    /// fragments.
    dirty: bool,
}

impl Clone for Rasterizer {
    /// Storage only: a clone starts empty (the buffers are scratch).
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// Wall time of the stages of one [`Rasterizer::rasterize_into`] call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RasterTimes {
    /// Snapping the vertices to fixed point (and emptying the keys after
    /// a call that panicked).
    pub snap: Duration,
    /// Setup, coverage and depth test of every triangle.
    pub triangles: Duration,
    /// Each pixel's winning key into its triangle, barycentrics and depth.
    pub resolve: Duration,
}

/// Which way a triangle faces on screen, from the sign of its fixed-point
/// area (exact: what decides its coverage and [`Cull::Back`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(i8)]
pub enum Facing {
    /// Counter-clockwise as the viewer sees it (the front of a CCW mesh).
    Front = -1,
    /// No area, or a corner that cannot be drawn (behind the eye, not
    /// finite, or too far off screen).
    #[default]
    None = 0,
    /// Clockwise as the viewer sees it.
    Back = 1,
}

impl Facing {
    /// The facing of a triangle with snapped corners `s`, in `i64`.
    pub(crate) fn of(s: [Snapped; 3]) -> Self {
        if s.contains(&Snapped::INVALID) {
            return Self::None;
        }
        let p = s.map(Snapped::point);
        // Screen y points down, so a front face has a negative area.
        match edge(p[0], p[1], p[2]).cmp(&0) {
            std::cmp::Ordering::Less => Self::Front,
            std::cmp::Ordering::Equal => Self::None,
            std::cmp::Ordering::Greater => Self::Back,
        }
    }
}

/// A vertex snapped to fixed point, or [`Snapped::INVALID`] (behind the eye,
/// not finite, or too far off screen).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Snapped {
    x: i32,
    y: i32,
}

impl Snapped {
    const INVALID: Self = Self { x: i32::MIN, y: i32::MIN };

    fn of(p: &Projected) -> Self {
        // `w > 1e-6` is false for NaN too.
        let limit = 1e6;
        let valid = p.w > 1e-6 && p.x.abs() <= limit && p.y.abs() <= limit;
        if !valid {
            return Self::INVALID;
        }
        // Round half away from zero without a libm call (f32::round is not
        // inlined); |c · 256| ≤ 2.56e8 fits an i32.
        let snap = |c: f32| {
            let v = c * SUBPIXEL;
            (v + 0.5f32.copysign(v)) as i32
        };
        Self { x: snap(p.x), y: snap(p.y) }
    }

    fn point(self) -> (i64, i64) {
        (i64::from(self.x), i64::from(self.y))
    }
}

/// A triangle ready for edge-function evaluation.
struct Setup {
    /// Fixed-point corners, reordered so that the signed area is positive.
    p: [(i64, i64); 3],
    /// Inclusive pixel bounds.
    x0: i64,
    x1: i64,
    y0: i64,
    y1: i64,
}

fn setup(v: [Projected; 3], width: u32, height: u32, cull: Cull) -> Option<Setup> {
    setup_snapped(v.map(|p| Snapped::of(&p)), width, height, cull)
}

#[inline(always)]
fn setup_snapped(s: [Snapped; 3], width: u32, height: u32, cull: Cull) -> Option<Setup> {
    if s.contains(&Snapped::INVALID) {
        return None;
    }
    let mut p = s.map(Snapped::point);
    let area = edge(p[0], p[1], p[2]);
    if area == 0 {
        return None;
    }
    if area > 0 {
        // Screen y points down, so a face that is counter-clockwise as the
        // viewer sees it (a front face) has negative area here.
        if cull == Cull::Back {
            return None;
        }
    } else {
        p.swap(1, 2);
    }
    let s = SUBPIXEL as i64;
    let half = s / 2;
    let (minx, maxx) = (p[0].0.min(p[1].0).min(p[2].0), p[0].0.max(p[1].0).max(p[2].0));
    let (miny, maxy) = (p[0].1.min(p[1].1).min(p[2].1), p[0].1.max(p[1].1).max(p[2].1));
    // Pixel x is covered only if its centre x·s + s/2 lies in [min, max].
    let x0 = div_ceil(minx - half, s).max(0);
    let x1 = (maxx - half).div_euclid(s).min(i64::from(width) - 1);
    let y0 = div_ceil(miny - half, s).max(0);
    let y1 = (maxy - half).div_euclid(s).min(i64::from(height) - 1);
    if x0 > x1 || y0 > y1 {
        return None;
    }
    Some(Setup { p, x0, x1, y0, y1 })
}

fn div_ceil(a: i64, b: i64) -> i64 {
    -((-a).div_euclid(b))
}

/// `(b − a) × (c − a)` in fixed point.
#[inline(always)]
fn edge(a: (i64, i64), b: (i64, i64), c: (i64, i64)) -> i64 {
    (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
}

/// 0 when the edge a → b owns pixel centres exactly on it, else −1.
#[inline(always)]
fn bias(a: (i64, i64), b: (i64, i64)) -> i64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    if dy > 0 || (dy == 0 && dx < 0) { 0 } else { -1 }
}

/// The floating-point side of a triangle: its corners in their own order
/// (the fixed-point setup's reordering does not reach the interpolants), and
/// what every pixel's interpolants need. Coverage is decided in fixed point;
/// barycentrics come from the unsnapped positions so that they are smooth in
/// the vertex positions (the backward pass differentiates exactly this).
/// [`resolve_lanes`] performs the same operations on eight pixels at once.
struct Interp {
    vs: [Projected; 3],
    inv_area: f32,
}

impl Interp {
    /// `None` for a triangle of zero floating-point area.
    #[inline(always)]
    fn new(vs: [Projected; 3]) -> Option<Self> {
        let farea = fe(&vs[0], &vs[1], vs[2].x, vs[2].y);
        if farea == 0.0 {
            return None;
        }
        Some(Self { vs, inv_area: 1.0 / farea })
    }

    /// Linear barycentrics of the pixel centre `(x, y)` and its NDC depth,
    /// held within the corners' ([`depth_within`]).
    #[inline(always)]
    fn at(&self, x: i64, y: i64) -> ([f32; 3], f32) {
        let (vs, inv_area) = (&self.vs, self.inv_area);
        let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
        let l = [
            fe(&vs[1], &vs[2], fx, fy) * inv_area,
            fe(&vs[2], &vs[0], fx, fy) * inv_area,
            fe(&vs[0], &vs[1], fx, fy) * inv_area,
        ];
        let d = l[0] * vs[0].z + l[1] * vs[1].z + l[2] * vs[2].z;
        (l, depth_within(d, vs))
    }

    /// Perspective-correct weights `(b1, b2)` of corners 1 and 2.
    #[inline(always)]
    fn bary(&self, l: [f32; 3]) -> [f32; 2] {
        let vs = &self.vs;
        let q = [l[0] * (1.0 / vs[0].w), l[1] * (1.0 / vs[1].w), l[2] * (1.0 / vs[2].w)];
        let sum = q[0] + q[1] + q[2];
        [q[1] / sum, q[2] / sum]
    }
}

/// The interpolated depth `d` held within the depths of the corners `vs`.
/// Coverage is decided on the snapped corners and the barycentrics on the
/// unsnapped ones, so a covered pixel centre can lie a little outside the
/// floating-point triangle, and a sliver's extrapolated depth far outside
/// its corners'. Held within them, a fragment is never nearer than its
/// nearest corner, which the occlusion test of whole clusters relies on. A
/// NaN stays NaN (and is no fragment).
#[inline(always)]
fn depth_within(d: f32, vs: &[Projected; 3]) -> f32 {
    let lo = vs[0].z.min(vs[1].z).min(vs[2].z);
    let hi = vs[0].z.max(vs[1].z).max(vs[2].z);
    if d < lo {
        lo
    } else if d > hi {
        hi
    } else {
        d
    }
}

#[inline(always)]
fn fe(a: &Projected, b: &Projected, px: f32, py: f32) -> f32 {
    (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x)
}

/// Calls `hit(x, y)` for every pixel centre of the triangle's bounds (which
/// [`setup_snapped`] clipped to the frame) that it covers under the fill
/// rule.
#[inline(always)]
fn for_each_covered(s: &Setup, mut hit: impl FnMut(i64, i64)) {
    let [a, b, c] = s.p;
    let (b0, b1, b2) = (bias(b, c), bias(c, a), bias(a, b));
    let sub = SUBPIXEL as i64;
    for y in s.y0..=s.y1 {
        let py = y * sub + sub / 2;
        for x in s.x0..=s.x1 {
            let px = (x * sub + sub / 2, py);
            let w0 = edge(b, c, px);
            let w1 = edge(c, a, px);
            let w2 = edge(a, b, px);
            if w0 + b0 >= 0 && w1 + b1 >= 0 && w2 + b2 >= 0 {
                hit(x, y);
            }
        }
    }
}

/// The pixel centres of row `y` (within the triangle's bounds) that
/// [`for_each_covered`] covers, as an inclusive range `(lo, hi)`, empty
/// when `lo > hi`. Each edge's test `e + bias ≥ 0` is linear in the pixel
/// x, `e = k − 256·Δy·x`, so it holds on a half-line whose end is an
/// integer division: exact, like the per-pixel test, and three divisions a
/// row instead of three edge functions a pixel.
#[inline(always)]
fn row_span(s: &Setup, y: i64) -> (i64, i64) {
    let [a, b, c] = s.p;
    let sub = SUBPIXEL as i64;
    let py = y * sub + sub / 2;
    let (mut lo, mut hi) = (s.x0, s.x1);
    for (p, q) in [(b, c), (c, a), (a, b)] {
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        // `edge(p, q, (x·256 + 128, py)) + bias` = k − 256·dy·x.
        let k = dx * (py - p.1) - dy * (sub / 2 - p.0) + bias(p, q);
        match dy.cmp(&0) {
            std::cmp::Ordering::Equal if k < 0 => return (1, 0),
            std::cmp::Ordering::Equal => {}
            std::cmp::Ordering::Greater => hi = hi.min(k.div_euclid(sub * dy)),
            // x ≥ k / (256·dy), a positive divisor for `div_ceil`.
            std::cmp::Ordering::Less => lo = lo.max(div_ceil(-k, -sub * dy)),
        }
    }
    (lo, hi)
}

/// Rasterizes one triangle into the whole frame, in the order of the scalar
/// reference: a fragment wins if it is strictly nearer than what the pixel
/// holds.
fn raster_triangle(
    (id, t): (u32, [u32; 3]),
    s: &Setup,
    v: &[Projected; 3],
    width: usize,
    frame: &mut Frame,
) {
    let Some(ip) = Interp::new(*v) else { return };
    for_each_covered(s, |x, y| {
        let (l, d) = ip.at(x, y);
        let i = y as usize * width + x as usize;
        if d < frame.depth[i] && d >= -1.0 {
            frame.depth[i] = d;
            frame.triangle[i] = id;
            frame.corners[i] = t;
            frame.bary[i] = ip.bary(l);
        }
    });
}

/// The visibility key of a fragment: ordered by depth, then by triangle id,
/// so that the minimum over any order of fragments is the fragment the
/// reference keeps (the nearest; on a tie, the first drawn). `−0` and `+0`
/// compare equal, as they do for the reference.
#[inline(always)]
fn key(depth: f32, id: u32) -> u64 {
    let bits = (depth + 0.0).to_bits();
    let ordered = if bits & 0x8000_0000 != 0 { !bits } else { bits | 0x8000_0000 };
    (u64::from(ordered) << 32) | u64::from(id)
}

/// The depth part of a fragment's [`key`].
#[inline(always)]
pub(crate) fn ordered_depth(depth: f32) -> u32 {
    (key(depth, 0) >> 32) as u32
}

/// No fragment.
const EMPTY_KEY: u64 = u64::MAX;

/// Triangles per parallel task of the triangle pass, at most.
pub(crate) const CHUNK: usize = 4096;

/// Triangles per parallel task of the triangle pass over `triangles` of
/// them: [`CHUNK`], or fewer (a multiple of [`CLUSTER`]) for a mesh of
/// under 16 chunks, so that a small mesh's triangles still spread over the
/// threads. The frame does not depend on it.
pub(crate) fn chunk_len(triangles: usize) -> usize {
    (triangles / 16).next_multiple_of(CLUSTER).clamp(CLUSTER, CHUNK)
}

/// The fragment of triangle `id` at depth `d` into its pixel's key: kept
/// if it lies in the depth range and is nearer (or, at the same depth, of
/// a lower id) than what the key holds.
#[inline(always)]
fn depth_test(slot: &AtomicU64, d: f32, id: u32) {
    if (-1.0..1.0).contains(&d) {
        let key = key(d, id);
        if key < slot.load(Ordering::Relaxed) {
            slot.fetch_min(key, Ordering::Relaxed);
        }
    }
}

/// Triangles whose bounds hold at least this many pixels are drawn after
/// their chunk, in bands of rows spread over the threads ([`Big`]).
const BIG: i64 = 1024;

/// Pixels of a large triangle's bounds per band.
const BAND: i64 = 4096;

/// A triangle of at least [`BIG`] pixels of bounds, set up and left for
/// [`TrianglePass::draw_big`]: one triangle alone would otherwise hold up
/// its chunk's thread while the others wait.
pub(crate) struct Big {
    id: u32,
    setup: Setup,
    ip: Interp,
}

/// Triangles whose bounds span fewer than this many subpixels in x and in
/// y take the lane path: their edge functions are exact in `i32`.
const SMALL: i32 = 2048;

/// What [`TrianglePass::small_lanes`] found for one triangle.
#[derive(Clone, Copy, Default)]
struct LaneHit {
    /// Bit `k` (0..4): the pixel centre `(x0 + (k & 1), y0 + (k >> 1))` is
    /// covered; [`LaneHit::SLOW`]: the scalar path must decide.
    mask: u32,
    x0: i32,
    y0: i32,
    /// Its facing; `None` for a triangle too large for the lanes' `i32`
    /// area, whose facing [`Facing::of`] decides.
    facing: Option<Facing>,
}

impl LaneHit {
    const SLOW: u32 = 1 << 8;
}

/// The shared inputs of the triangle pass.
pub(crate) struct TrianglePass<'a> {
    snapped: &'a [Snapped],
    vertices: &'a [Projected],
    pub(crate) keys: &'a [AtomicU64],
    pub(crate) width: u32,
    pub(crate) height: u32,
    cull: Cull,
}

/// One chunk of the triangle pass, compiled for the CPU's instruction set.
struct ChunkRun<'a> {
    pass: &'a TrianglePass<'a>,
    first: u32,
    chunk: &'a [[u32; 3]],
    facing: &'a mut [Facing],
    big: &'a mut Vec<Big>,
}

impl pulp::WithSimd for ChunkRun<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.pass.run(self.first, self.chunk, self.facing, self.big);
    }
}

/// One band of rows of a [`Big`] triangle, compiled for the CPU's
/// instruction set.
struct BandRun<'a> {
    pass: &'a TrianglePass<'a>,
    big: &'a [Big],
    /// The triangle and its first and last rows.
    band: (usize, i64, i64),
}

impl pulp::WithSimd for BandRun<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let (k, y0, y1) = self.band;
        let b = &self.big[k];
        for y in y0..=y1 {
            let (lo, hi) = row_span(&b.setup, y);
            if lo <= hi {
                self.pass.span(&b.ip, b.id, y, (lo, hi));
            }
        }
    }
}

impl TrianglePass<'_> {
    /// Rasterizes `chunk`, whose first triangle has id `first`, into the
    /// keys: groups of [`LANES`] triangles are tested on lanes, and only
    /// the triangles the lanes cannot decide (large ones, or more than
    /// 2 × 2 candidate pixels) take the scalar setup, and the largest of
    /// those are pushed to `big` for [`TrianglePass::draw_big`]. Writes
    /// each triangle's facing into `facing`.
    #[inline(always)]
    pub(crate) fn run(
        &self,
        first: u32,
        chunk: &[[u32; 3]],
        facing: &mut [Facing],
        big: &mut Vec<Big>,
    ) {
        let mut groups = chunk.chunks_exact(LANES);
        let mut faces = facing.chunks_exact_mut(LANES);
        let mut id = first;
        for (group, faces) in groups.by_ref().zip(faces.by_ref()) {
            let mut corners = [[Snapped::default(); 3]; LANES];
            for (c, t) in corners.iter_mut().zip(group) {
                *c = t.map(|v| self.snapped[v as usize]);
            }
            let hits = self.small_lanes(&corners);
            for ((f, hit), c) in faces.iter_mut().zip(&hits).zip(&corners) {
                *f = hit.facing.unwrap_or_else(|| Facing::of(*c));
            }
            // The lanes with covered pixels, as bits: one loop over them
            // instead of a hard-to-predict branch per lane.
            let (mut live, mut slow) = (0u32, 0u32);
            for (i, hit) in hits.iter().enumerate() {
                live |= u32::from(hit.mask != 0 && hit.mask != LaneHit::SLOW) << i;
                slow |= u32::from(hit.mask == LaneHit::SLOW) << i;
            }
            while slow != 0 {
                let i = slow.trailing_zeros() as usize;
                slow &= slow - 1;
                self.scalar(id + i as u32, &group[i], corners[i], big);
            }
            while live != 0 {
                let i = live.trailing_zeros() as usize;
                live &= live - 1;
                let hit = hits[i];
                if let Some(ip) = Interp::new(self.corners(&group[i])) {
                    let mut m = hit.mask;
                    while m != 0 {
                        let k = m.trailing_zeros();
                        m &= m - 1;
                        let (x, y) = (hit.x0 + (k & 1) as i32, hit.y0 + (k >> 1) as i32);
                        self.fragment(&ip, id + i as u32, i64::from(x), i64::from(y));
                    }
                }
            }
            id += LANES as u32;
        }
        for (t, f) in groups.remainder().iter().zip(faces.into_remainder()) {
            let corners = t.map(|v| self.snapped[v as usize]);
            *f = Facing::of(corners);
            self.scalar(id, t, corners, big);
            id += 1;
        }
    }

    /// The setup and coverage of [`setup_snapped`] and [`for_each_covered`]
    /// for eight triangles at once, without branches, for the triangles
    /// whose bounds span fewer than [`SMALL`] subpixels (every product of
    /// their edge functions is then below 2²³) and at most 2 × 2 pixel
    /// centres; the rest are marked [`LaneHit::SLOW`]. Coverage is integer
    /// arithmetic, so the lanes decide exactly what the scalar path does.
    #[inline(always)]
    fn small_lanes(&self, corners: &[[Snapped; 3]; LANES]) -> [LaneHit; LANES] {
        let (w, h) = (self.width as i32, self.height as i32);
        let back = self.cull == Cull::Back;
        let half = SUBPIXEL as i32 / 2;
        // Structure of arrays, so that every step below is one loop over
        // the lanes that LLVM vectorizes.
        let lane = |f: &dyn Fn(usize) -> i32| -> [i32; LANES] { std::array::from_fn(f) };
        let (ax, ay) = (lane(&|i| corners[i][0].x), lane(&|i| corners[i][0].y));
        let (bx0, by0) = (lane(&|i| corners[i][1].x), lane(&|i| corners[i][1].y));
        let (cx0, cy0) = (lane(&|i| corners[i][2].x), lane(&|i| corners[i][2].y));
        let mut mask = [0u32; LANES];
        let mut x0 = [0i32; LANES];
        let mut y0 = [0i32; LANES];
        // -1, 0, 1 as `Facing`; 2 where the area may not fit an `i32`.
        let mut facing = [0i8; LANES];
        for i in 0..LANES {
            let invalid = Snapped::INVALID.x;
            let valid = ax[i] != invalid && bx0[i] != invalid && cx0[i] != invalid;
            let (minx, maxx) = (ax[i].min(bx0[i]).min(cx0[i]), ax[i].max(bx0[i]).max(cx0[i]));
            let (miny, maxy) = (ay[i].min(by0[i]).min(cy0[i]), ay[i].max(by0[i]).max(cy0[i]));
            let small = maxx.wrapping_sub(minx) < SMALL && maxy.wrapping_sub(miny) < SMALL;
            // Pixel bounds as in `setup_snapped` (shifts are floor
            // divisions by 256).
            let px0 = (minx.wrapping_sub(half).wrapping_add(255) >> 8).max(0);
            let px1 = (maxx.wrapping_sub(half) >> 8).min(w - 1);
            let py0 = (miny.wrapping_sub(half).wrapping_add(255) >> 8).max(0);
            let py1 = (maxy.wrapping_sub(half) >> 8).min(h - 1);
            let empty = px0 > px1 || py0 > py1;
            let fits = px1.wrapping_sub(px0) <= 1 && py1.wrapping_sub(py0) <= 1;
            let (e1x, e1y) = (bx0[i].wrapping_sub(ax[i]), by0[i].wrapping_sub(ay[i]));
            let (e2x, e2y) = (cx0[i].wrapping_sub(ax[i]), cy0[i].wrapping_sub(ay[i]));
            let area = e1x.wrapping_mul(e2y).wrapping_sub(e1y.wrapping_mul(e2x));
            let culled = area == 0 || (back && area > 0);
            let (bx, by, cx, cy) = if area < 0 {
                (cx0[i], cy0[i], bx0[i], by0[i])
            } else {
                (bx0[i], by0[i], cx0[i], cy0[i])
            };
            let (qx, qy) = (
                px0.wrapping_mul(256).wrapping_add(half),
                py0.wrapping_mul(256).wrapping_add(half),
            );
            let mut inside = [true; 4];
            for (p, q) in
                [((bx, by), (cx, cy)), ((cx, cy), (ax[i], ay[i])), ((ax[i], ay[i]), (bx, by))]
            {
                let (dx, dy) = (q.0.wrapping_sub(p.0), q.1.wrapping_sub(p.1));
                let bias = if dy > 0 || (dy == 0 && dx < 0) { 0 } else { -1 };
                let e = dx
                    .wrapping_mul(qy.wrapping_sub(p.1))
                    .wrapping_sub(dy.wrapping_mul(qx.wrapping_sub(p.0)))
                    .wrapping_add(bias);
                // One pixel right: −Δy·256; one pixel down: +Δx·256.
                let (sx, sy) = (dy.wrapping_mul(256), dx.wrapping_mul(256));
                inside[0] &= e >= 0;
                inside[1] &= e.wrapping_sub(sx) >= 0;
                inside[2] &= e.wrapping_add(sy) >= 0;
                inside[3] &= e.wrapping_sub(sx).wrapping_add(sy) >= 0;
            }
            let (wide, tall) = (px1 > px0, py1 > py0);
            let m = u32::from(inside[0])
                | u32::from(inside[1] && wide) << 1
                | u32::from(inside[2] && tall) << 2
                | u32::from(inside[3] && wide && tall) << 3;
            let slow = valid && !empty && (!small || (!culled && !fits));
            let fast = valid && !empty && small && !culled && fits;
            mask[i] = if slow {
                LaneHit::SLOW
            } else if fast {
                m
            } else {
                0
            };
            (x0[i], y0[i]) = (px0, py0);
            facing[i] = if !valid {
                0
            } else if !small {
                2
            } else {
                i8::from(area > 0) - i8::from(area < 0)
            };
        }
        std::array::from_fn(|i| LaneHit {
            mask: mask[i],
            x0: x0[i],
            y0: y0[i],
            facing: match facing[i] {
                -1 => Some(Facing::Front),
                0 => Some(Facing::None),
                1 => Some(Facing::Back),
                _ => None,
            },
        })
    }

    /// The scalar setup and coverage of one triangle, row span by row
    /// span ([`row_span`]), or, with [`BIG`] pixels of bounds or more, its
    /// setup pushed to `big`.
    fn scalar(&self, id: u32, t: &[u32; 3], corners: [Snapped; 3], big: &mut Vec<Big>) {
        let Some(s) = setup_snapped(corners, self.width, self.height, self.cull) else { return };
        if (s.x1 - s.x0 + 1) * (s.y1 - s.y0 + 1) >= BIG {
            // No fragment either way without a floating-point area.
            if let Some(ip) = Interp::new(self.corners(t)) {
                big.push(Big { id, setup: s, ip });
            }
            return;
        }
        // The corners' floats are loaded only once a pixel is covered.
        let mut ip = None;
        for y in s.y0..=s.y1 {
            let (lo, hi) = row_span(&s, y);
            if lo > hi {
                continue;
            }
            match ip.get_or_insert_with(|| Interp::new(self.corners(t))) {
                Some(ip) => self.span(ip, id, y, (lo, hi)),
                None => return,
            }
        }
    }

    /// [`TrianglePass::fragment`] of the pixels `lo..=hi` of row `y`, the
    /// depths of [`LANES`] pixels at a time: [`Interp::at`]'s operations in
    /// its order (the per-row and per-triangle factors taken out are the
    /// same products of the same operands), so the same bits.
    #[inline(always)]
    fn span(&self, ip: &Interp, id: u32, y: i64, (lo, hi): (i64, i64)) {
        let vs = &ip.vs;
        let fy = y as f32 + 0.5;
        // `fe(a, b, fx, fy)` = (b.x − a.x)·(fy − a.y) − (b.y − a.y)·(fx − a.x).
        let edge = |a: &Projected, b: &Projected| ((b.x - a.x) * (fy - a.y), b.y - a.y, a.x);
        let e = [edge(&vs[1], &vs[2]), edge(&vs[2], &vs[0]), edge(&vs[0], &vs[1])];
        let row = &self.keys[y as usize * self.width as usize..];
        let mut x = lo;
        while x <= hi {
            let mut d = [0f32; LANES];
            for (i, d) in d.iter_mut().enumerate() {
                let fx = (x + i as i64) as f32 + 0.5;
                let l = e.map(|(k, dy, ax)| (k - dy * (fx - ax)) * ip.inv_area);
                *d = depth_within(l[0] * vs[0].z + l[1] * vs[1].z + l[2] * vs[2].z, vs);
            }
            let n = ((hi - x + 1) as usize).min(LANES);
            for (i, &d) in d.iter().enumerate().take(n) {
                depth_test(&row[x as usize + i], d, id);
            }
            x += LANES as i64;
        }
    }

    /// `run(item, big)` for every item of `chunks` (each a chunk of
    /// triangles for [`TrianglePass::run`], which leaves its large ones in
    /// `big`), then the large triangles of all of them
    /// ([`TrianglePass::draw_big`]).
    pub(crate) fn run_chunks<I: ParallelIterator>(
        &self,
        chunks: I,
        run: impl Fn(I::Item, &mut Vec<Big>) + Sync + Send,
    ) {
        let big = chunks
            .fold(Vec::new, |mut big, item| {
                run(item, &mut big);
                big
            })
            .reduce(Vec::new, |mut a, mut b| {
                a.append(&mut b);
                a
            });
        self.draw_big(&big);
    }

    /// Draws the triangles [`TrianglePass::run`] left in `big`, in bands of
    /// about [`BAND`] pixels of bounds, the bands in parallel: the same
    /// fragments, and the keys' minimum makes their order irrelevant.
    fn draw_big(&self, big: &[Big]) {
        if big.is_empty() {
            return;
        }
        let mut bands = Vec::new();
        for (k, b) in big.iter().enumerate() {
            let s = &b.setup;
            let rows = (BAND / (s.x1 - s.x0 + 1)).max(1);
            let mut y = s.y0;
            while y <= s.y1 {
                bands.push((k, y, (y + rows - 1).min(s.y1)));
                y += rows;
            }
        }
        let arch = pulp::Arch::new();
        bands.par_iter().with_max_len(1).for_each(|&band| {
            arch.dispatch(BandRun { pass: self, big, band });
        });
    }

    #[inline(always)]
    fn corners(&self, t: &[u32; 3]) -> [Projected; 3] {
        t.map(|v| self.vertices[v as usize])
    }

    /// Depth-tests one covered pixel centre into its key.
    #[inline(always)]
    fn fragment(&self, ip: &Interp, id: u32, x: i64, y: i64) {
        let (_, d) = ip.at(x, y);
        depth_test(&self.keys[y as usize * self.width as usize + x as usize], d, id);
    }
}

impl Rasterizer {
    /// Rasterizes `triangles` over projected vertices into `frame` (which
    /// must have its size: [`Frame::reset`] or [`Frame::resize`]).
    ///
    /// Every pixel keeps its nearest fragment, and on a tie in depth the
    /// lower triangle id: the result equals [`rasterize_reference`]'s bit
    /// for bit, for any thread count. Triangles are rasterized in parallel
    /// into one 64-bit key per pixel (depth, then id) by an atomic minimum,
    /// which makes the order irrelevant; a last pass per pixel turns the
    /// winning key into the triangle id, barycentrics and depth, eight
    /// pixels at a time. A triangle that covers no pixel centre costs its
    /// setup only, on lanes with seven others.
    pub fn rasterize_into(
        &mut self,
        vertices: &[Projected],
        triangles: &[[u32; 3]],
        cull: Cull,
        frame: &mut Frame,
    ) {
        self.rasterize(vertices, triangles, None, cull, frame);
    }

    /// [`Rasterizer::rasterize_into`] of `mesh`'s triangles, and each
    /// pixel's silhouette edges into [`Frame::silhouette`]
    /// ([`EdgeMesh::silhouette_edges`] under this call's facings), found in
    /// the same pass over the pixels.
    pub fn rasterize_with_silhouettes(
        &mut self,
        vertices: &[Projected],
        mesh: &EdgeMesh,
        cull: Cull,
        frame: &mut Frame,
    ) {
        self.rasterize(vertices, &mesh.triangles, Some((mesh, None)), cull, frame);
    }

    /// [`Rasterizer::rasterize_with_silhouettes`], the same frame and
    /// facings bit for bit, with the triangles taken in clusters, and those
    /// that `occluders` bound behind what nearer clusters drew skipped
    /// whole (see the [`occlusion`](crate::occlusion) module). `occluders`
    /// must bound the positions `vertices` were projected from, with the
    /// matrix they were projected with.
    ///
    /// # Panics
    /// When `occluders` bound another number of clusters than `mesh` has.
    pub fn rasterize_occluded(
        &mut self,
        vertices: &[Projected],
        mesh: &EdgeMesh,
        occluders: Occluders<'_>,
        cull: Cull,
        frame: &mut Frame,
    ) {
        assert_eq!(
            occluders.bounds.len(),
            mesh.clusters.len(),
            "cluster bounds of this mesh (EdgeMesh::bound_clusters)"
        );
        self.rasterize(vertices, &mesh.triangles, Some((mesh, Some(occluders))), cull, frame);
    }

    fn rasterize(
        &mut self,
        vertices: &[Projected],
        triangles: &[[u32; 3]],
        mesh: Option<(&EdgeMesh, Option<Occluders<'_>>)>,
        cull: Cull,
        frame: &mut Frame,
    ) {
        let start = Instant::now();
        let (width, height) = (frame.width, frame.height);
        let w = width as usize;
        let n = w * height as usize;
        self.snapped.resize(vertices.len(), Snapped::default());
        self.snapped
            .par_iter_mut()
            .zip(vertices.par_iter())
            .with_min_len(8192)
            .for_each(|(s, p)| *s = Snapped::of(p));
        if self.keys.len() < n {
            self.keys.resize_with(n, || AtomicU64::new(EMPTY_KEY));
        }
        if self.dirty {
            let keys = &self.keys;
            keys.par_iter().with_min_len(8192).for_each(|k| k.store(EMPTY_KEY, Ordering::Relaxed));
        }
        self.dirty = true;
        let keys = &self.keys[..n];
        let snapped = &self.snapped;
        let arch = pulp::Arch::new();
        let snapped_at = Instant::now();
        // Every entry is written below, or its cluster is skipped.
        self.facing.resize(triangles.len(), Facing::None);
        let pass = TrianglePass { snapped, vertices, keys, width, height, cull };
        match mesh {
            Some((mesh, Some(occluders))) => {
                let (clusters, facing) = ((&mesh.clusters, occluders), &mut self.facing);
                self.occlusion.run(&pass, clusters, triangles, facing);
            }
            _ => {
                self.occlusion.clear();
                let len = chunk_len(triangles.len());
                let facing = self.facing.par_chunks_mut(len);
                let chunks = triangles.par_chunks(len).zip(facing).enumerate();
                pass.run_chunks(chunks, |(c, (chunk, facing)), big| {
                    // AVX2 where the CPU has it: the same operations on
                    // wider registers, so the same bits.
                    let first = (c * len) as u32;
                    arch.dispatch(ChunkRun { pass: &pass, first, chunk, facing, big });
                });
            }
        }
        let covered_at = Instant::now();
        let facing = self.occlusion.facings(&self.facing, snapped, triangles);
        let across = mesh.map(|(m, _)| &m.across[..]);
        let resolve = Resolve { keys, triangles, vertices, width: w, across, facing };
        frame
            .triangle
            .par_chunks_mut(w)
            .zip(frame.bary.par_chunks_mut(w))
            .zip(frame.depth.par_chunks_mut(w))
            .zip(frame.corners.par_chunks_mut(w))
            .zip(frame.silhouette.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, ((((triangle, bary), depth), corners), silhouette))| {
                let resolve = &resolve;
                arch.dispatch(ResolveRow {
                    resolve,
                    y,
                    triangle,
                    bary,
                    depth,
                    corners,
                    silhouette,
                });
            });
        self.dirty = false;
        self.times = RasterTimes {
            snap: snapped_at - start,
            triangles: covered_at - snapped_at,
            resolve: covered_at.elapsed(),
        };
    }

    /// The [`Facing`] of every triangle of the last call, culled or not,
    /// on screen or not, skipped by the occlusion test or not; `triangles`
    /// are the call's.
    #[must_use]
    pub fn facings<'a>(&'a self, triangles: &'a [[u32; 3]]) -> Facings<'a> {
        self.occlusion.facings(&self.facing, &self.snapped, triangles)
    }

    /// How many triangles the last call's occlusion test skipped (none
    /// without one): those of clusters off the frame, and of clusters
    /// behind every pixel they could reach.
    #[must_use]
    pub fn skipped_triangles(&self) -> usize {
        self.occlusion.skipped(self.facing.len())
    }

    /// The stage times of the last [`Rasterizer::rasterize_into`] call.
    #[must_use]
    pub fn times(&self) -> RasterTimes {
        self.times
    }
}

/// The inputs of the last pass, which turns each pixel's winning key into
/// its triangle id, barycentrics and depth.
struct Resolve<'a> {
    keys: &'a [AtomicU64],
    triangles: &'a [[u32; 3]],
    vertices: &'a [Projected],
    width: usize,
    /// The neighbours of the triangles ([`EdgeMesh`]), for the silhouette
    /// masks.
    across: Option<&'a [[u32; 3]]>,
    facing: Facings<'a>,
}

/// One row of the resolve, compiled for the CPU's instruction set.
struct ResolveRow<'a> {
    resolve: &'a Resolve<'a>,
    y: usize,
    triangle: &'a mut [u32],
    bary: &'a mut [[f32; 2]],
    depth: &'a mut [f32],
    corners: &'a mut [[u32; 3]],
    silhouette: &'a mut [u8],
}

impl pulp::WithSimd for ResolveRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Self { resolve, y, triangle, bary, depth, corners, silhouette } = self;
        let keys = &resolve.keys[y * resolve.width..][..resolve.width];
        // Batches of BATCH pixels, in three passes whose loads do not
        // depend on each other within a pass (the keys, then the winning
        // triangles and their neighbours, then their corners and the
        // neighbours' facings), so that the cache misses of a batch overlap
        // instead of forming one chain per pixel.
        let rows = triangle
            .chunks_mut(BATCH)
            .zip(bary.chunks_mut(BATCH))
            .zip(depth.chunks_mut(BATCH))
            .zip(corners.chunks_mut(BATCH))
            .zip(silhouette.chunks_mut(BATCH));
        for (b, (keys, ((((tri, bary), depth), corners), sil))) in
            keys.chunks(BATCH).zip(rows).enumerate()
        {
            let mut ids = [EMPTY; BATCH];
            let mut live = 0u64;
            for (i, k) in keys.iter().enumerate() {
                let key = k.load(Ordering::Relaxed);
                if key != EMPTY_KEY {
                    // Empty again for the next call.
                    k.store(EMPTY_KEY, Ordering::Relaxed);
                    ids[i] = key as u32;
                    live |= 1 << i;
                }
            }
            sil.fill(0);
            if live == 0 {
                tri.fill(EMPTY);
                bary.fill([0.0; 2]);
                depth.fill(1.0);
                corners.fill([EMPTY; 3]);
                continue;
            }
            let mut ts = [[EMPTY; 3]; BATCH];
            let mut bits = live;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                ts[i] = resolve.triangles[ids[i] as usize];
            }
            if let Some(neighbours) = resolve.across {
                let mut across = [[NONE; 3]; BATCH];
                let mut bits = live;
                while bits != 0 {
                    let i = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    across[i] = neighbours[ids[i] as usize];
                }
                let mut bits = live;
                while bits != 0 {
                    let i = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let own = resolve.facing.get(ids[i] as usize);
                    sil[i] = silhouette_mask(own, across[i], resolve.facing);
                }
            }
            let mut vs = [DUMMY; BATCH];
            let mut bits = live;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                vs[i] = ts[i].map(|v| resolve.vertices[v as usize]);
            }
            let groups = ts.chunks(LANES).zip(vs.chunks_exact(LANES)).zip(ids.chunks(LANES));
            for (g, ((ts, vs), ids)) in groups.enumerate().take(tri.len().div_ceil(LANES)) {
                let at = g * LANES;
                let n = (tri.len() - at).min(LANES);
                let (tri, bary) = (&mut tri[at..at + n], &mut bary[at..at + n]);
                let (depth, corners) = (&mut depth[at..at + n], &mut corners[at..at + n]);
                if (live >> at) & ((1 << LANES) - 1) == 0 {
                    tri.fill(EMPTY);
                    bary.fill([0.0; 2]);
                    depth.fill(1.0);
                    corners.fill([EMPTY; 3]);
                    continue;
                }
                let vs: &[[Projected; 3]; LANES] = vs.try_into().unwrap_or(&[DUMMY; LANES]);
                let (bl, dl) = resolve_lanes(vs, b * BATCH + at, y);
                for i in 0..n {
                    corners[i] = ts[i];
                    (tri[i], bary[i], depth[i]) = if ids[i] == EMPTY {
                        (EMPTY, [0.0; 2], 1.0)
                    } else {
                        (ids[i], bl[i], dl[i])
                    };
                }
            }
        }
    }
}

/// Pixels of a row resolved together (a multiple of [`LANES`], at most 64:
/// one bit each in a mask).
const BATCH: usize = 64;

/// A triangle of unit area standing in for empty pixels on the lanes.
const DUMMY: [Projected; 3] = [
    Projected { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
    Projected { x: 1.0, y: 0.0, z: 0.0, w: 1.0 },
    Projected { x: 0.0, y: 1.0, z: 0.0, w: 1.0 },
];

/// [`Interp::new`], [`Interp::at`] and [`Interp::bary`] of the pixels
/// `(x0 + i, y)`, each for its own triangle `vs[i]`: the same operations in
/// the same order, on lanes.
#[inline(always)]
fn resolve_lanes(
    vs: &[[Projected; 3]; LANES],
    x0: usize,
    y: usize,
) -> ([[f32; 2]; LANES], [f32; LANES]) {
    let c = |k: usize, f: fn(&Projected) -> f32| -> [f32; LANES] {
        std::array::from_fn(|i| f(&vs[i][k]))
    };
    let (x_, y_, z_, w_) =
        (|p: &Projected| p.x, |p: &Projected| p.y, |p: &Projected| p.z, |p: &Projected| p.w);
    let v = [0, 1, 2].map(|k| (c(k, x_), c(k, y_), c(k, z_), c(k, w_)));
    let fy = y as f32 + 0.5;
    let mut bary = [[0.0; 2]; LANES];
    let mut depth = [0.0; LANES];
    for i in 0..LANES {
        let p =
            [0, 1, 2].map(|k| Projected { x: v[k].0[i], y: v[k].1[i], z: v[k].2[i], w: v[k].3[i] });
        let fx = (x0 + i) as f32 + 0.5;
        let inv_area = 1.0 / fe(&p[0], &p[1], p[2].x, p[2].y);
        let l = [
            fe(&p[1], &p[2], fx, fy) * inv_area,
            fe(&p[2], &p[0], fx, fy) * inv_area,
            fe(&p[0], &p[1], fx, fy) * inv_area,
        ];
        depth[i] = depth_within(l[0] * p[0].z + l[1] * p[1].z + l[2] * p[2].z, &p);
        let q = [l[0] * (1.0 / p[0].w), l[1] * (1.0 / p[1].w), l[2] * (1.0 / p[2].w)];
        let sum = q[0] + q[1] + q[2];
        bary[i] = [q[1] / sum, q[2] / sum];
    }
    (bary, depth)
}

/// The scalar reference: every triangle against every pixel of its box,
/// single-threaded, in triangle order. Same fill rule and depth test.
pub fn rasterize_reference(
    vertices: &[Projected],
    triangles: &[[u32; 3]],
    cull: Cull,
    frame: &mut Frame,
) {
    let (width, height) = (frame.width, frame.height);
    for (id, t) in triangles.iter().enumerate() {
        let v = [vertices[t[0] as usize], vertices[t[1] as usize], vertices[t[2] as usize]];
        if let Some(s) = setup(v, width, height, cull) {
            raster_triangle((id as u32, *t), &s, &v, width as usize, frame);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use umesh_core::{Camera, TriMesh, camera::DEFAULT_FOV, sample};

    fn render(
        mesh: &TriMesh,
        cam: &Camera,
        size: u32,
        cull: Cull,
    ) -> (Frame, Frame, Vec<Projected>) {
        let m = cam.view_projection(1.0);
        let mut pv = vec![Projected::default(); mesh.vertex_count()];
        project_into(&mesh.positions, &m, size, size, &mut pv);
        let (mut a, mut b) = (Frame::default(), Frame::default());
        a.reset(size, size);
        b.reset(size, size);
        Rasterizer::default().rasterize_into(&pv, &mesh.triangles, cull, &mut a);
        rasterize_reference(&pv, &mesh.triangles, cull, &mut b);
        (a, b, pv)
    }

    /// Coverage count of every pixel by front faces, with the fill rule.
    fn coverage(pv: &[Projected], tris: &[[u32; 3]], size: u32) -> Vec<u32> {
        let mut count = vec![0u32; (size * size) as usize];
        for t in tris {
            let v = [pv[t[0] as usize], pv[t[1] as usize], pv[t[2] as usize]];
            let Some(s) = setup(v, size, size, Cull::Back) else { continue };
            let [a, b, c] = s.p;
            for y in s.y0..=s.y1 {
                for x in s.x0..=s.x1 {
                    let p = (x * 256 + 128, y * 256 + 128);
                    if edge(b, c, p) + bias(b, c) >= 0
                        && edge(c, a, p) + bias(c, a) >= 0
                        && edge(a, b, p) + bias(a, b) >= 0
                    {
                        count[(y as u32 * size + x as u32) as usize] += 1;
                    }
                }
            }
        }
        count
    }

    #[test]
    fn closed_sphere_covers_each_pixel_once_and_matches_reference() {
        let mesh = sample::icosphere(24);
        let cam = Camera::framing(Vec3::new(0.3, 0.5, 1.0), 1.2, DEFAULT_FOV);
        let (fast, reference, pv) = render(&mesh, &cam, 128, Cull::None);
        assert_eq!(fast, reference);
        let count = coverage(&pv, &mesh.triangles, 128);
        let covered = fast.triangle.iter().filter(|&&t| t != EMPTY).count();
        assert!(count.iter().all(|&c| c <= 1), "a pixel was hit twice");
        assert_eq!(count.iter().filter(|&&c| c == 1).count(), covered, "front faces leave no gaps");
    }

    #[test]
    fn thin_fan_covers_each_pixel_once() {
        // 10⁴ thin triangles around a hub, facing the camera.
        let n = 10_000u32;
        let mut positions = vec![Vec3::ZERO];
        for i in 0..=n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            positions.push(Vec3::new(a.cos() * 0.5, a.sin() * 0.5, 0.0));
        }
        let triangles: Vec<[u32; 3]> = (0..n).map(|i| [0, 1 + i, 2 + i]).collect();
        let mesh = TriMesh::new(positions, triangles);
        let cam = Camera::look_at(Vec3::new(0.0, 0.0, 2.0), Vec3::ZERO, DEFAULT_FOV);
        let (fast, reference, pv) = render(&mesh, &cam, 160, Cull::Back);
        assert_eq!(fast, reference);
        let count = coverage(&pv, &mesh.triangles, 160);
        assert!(count.iter().all(|&c| c <= 1));
        let inside = fast.triangle.iter().filter(|&&t| t != EMPTY).count();
        assert_eq!(count.iter().filter(|&&c| c == 1).count(), inside);
        // The disk of radius 0.5 at distance 2 covers about π r² of the frame.
        assert!(inside > 3000, "{inside}");
    }

    #[test]
    fn barycentrics_reproduce_positions() {
        let mesh = sample::icosphere(4);
        let cam = Camera::framing(Vec3::Z, 1.0, DEFAULT_FOV);
        let (frame, _, _) = render(&mesh, &cam, 64, Cull::Back);
        let m = cam.view_projection(1.0);
        for (i, (&t, b)) in frame.triangle.iter().zip(&frame.bary).enumerate() {
            if t == EMPTY {
                continue;
            }
            let [a, bb, c] = mesh.triangles[t as usize].map(|k| mesh.positions[k as usize]);
            let p = a * (1.0 - b[0] - b[1]) + bb * b[0] + c * b[1];
            let s = m.project_point3(p);
            let (px, py) = (32.0 * (1.0 + s.x), 32.0 * (1.0 - s.y));
            let (x, y) = ((i % 64) as f32 + 0.5, (i / 64) as f32 + 0.5);
            assert!((px - x).abs() < 0.02 && (py - y).abs() < 0.02, "{px},{py} vs {x},{y}");
        }
    }

    #[test]
    fn a_call_that_panicked_leaves_no_fragments_behind() {
        let mesh = sample::icosphere(12);
        let cam = Camera::framing(Vec3::new(0.3, 0.5, 1.0), 1.2, DEFAULT_FOV);
        let (_, reference, pv) = render(&mesh, &cam, 64, Cull::None);
        let mut r = Rasterizer::default();
        let mut frame = Frame::default();
        frame.reset(64, 64);
        // Every triangle, then one with a vertex that does not exist: the
        // call panics after it has written keys.
        let mut bad = mesh.triangles.clone();
        bad.push([0, 1, pv.len() as u32]);
        let panicked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            r.rasterize_into(&pv, &bad, Cull::None, &mut frame);
        }));
        assert!(panicked.is_err());
        // The same rasterizer on an empty mesh, then on the mesh.
        r.rasterize_into(&pv, &[], Cull::None, &mut frame);
        assert!(frame.triangle.iter().all(|&t| t == EMPTY));
        r.rasterize_into(&pv, &mesh.triangles, Cull::None, &mut frame);
        assert_eq!(frame, reference);
    }

    /// A flat `n × n` grid of quads in the plane z = 0, each split in two
    /// counter-clockwise triangles seen from +z.
    pub(crate) fn grid(n: u32) -> TriMesh {
        let mut positions = Vec::new();
        for y in 0..=n {
            for x in 0..=n {
                positions.push(Vec3::new(
                    x as f32 / n as f32 - 0.5,
                    y as f32 / n as f32 - 0.5,
                    0.0,
                ));
            }
        }
        let at = |x: u32, y: u32| y * (n + 1) + x;
        let mut triangles = Vec::new();
        for y in 0..n {
            for x in 0..n {
                triangles.push([at(x, y), at(x + 1, y), at(x + 1, y + 1)]);
                triangles.push([at(x, y), at(x + 1, y + 1), at(x, y + 1)]);
            }
        }
        TriMesh::new(positions, triangles)
    }

    /// Each pixel's silhouette edges as vertex pairs (smaller id first).
    fn silhouette_pairs(mesh: &TriMesh, frame: &Frame) -> Vec<Vec<(u32, u32)>> {
        let pair = |a: u32, b: u32| (a.min(b), a.max(b));
        frame
            .triangle
            .iter()
            .zip(&frame.silhouette)
            .map(|(&t, &m)| {
                let mut edges: Vec<_> = (0..3)
                    .filter(|&k| t != EMPTY && m & (1 << k) != 0)
                    .map(|k| {
                        let c = mesh.triangles[t as usize];
                        pair(c[k], c[(k + 1) % 3])
                    })
                    .collect();
                edges.sort_unstable();
                edges
            })
            .collect()
    }

    fn render_silhouettes(mesh: &TriMesh, cam: &Camera, size: u32) -> (Frame, Rasterizer) {
        let m = cam.view_projection(1.0);
        let mut pv = vec![Projected::default(); mesh.vertex_count()];
        project_into(&mesh.positions, &m, size, size, &mut pv);
        let mut frame = Frame::default();
        frame.reset(size, size);
        let mut r = Rasterizer::default();
        r.rasterize_with_silhouettes(&pv, &EdgeMesh::new(mesh), Cull::None, &mut frame);
        (frame, r)
    }

    #[test]
    fn silhouettes_are_the_outline_and_the_fold_whatever_the_winding() {
        // A flat grid seen from the front: only its border is a silhouette.
        let mesh = grid(12);
        let cam = Camera::look_at(Vec3::new(0.1, 0.2, 1.6), Vec3::ZERO, DEFAULT_FOV);
        let (frame, r) = render_silhouettes(&mesh, &cam, 96);
        let edges = EdgeMesh::new(&mesh);
        let border = |(a, b): (u32, u32)| {
            let on = |v: u32| {
                let (x, y) = (v % 13, v / 13);
                [x == 0 || x == 12, y == 0 || y == 12]
            };
            let (pa, pb) = (on(a), on(b));
            (pa[0] && pb[0] && a % 13 == b % 13) || (pa[1] && pb[1] && a / 13 == b / 13)
        };
        let pairs = silhouette_pairs(&mesh, &frame);
        let mut seen = 0;
        for (i, (&t, p)) in frame.triangle.iter().zip(&pairs).enumerate() {
            if t != EMPTY {
                assert_eq!(
                    frame.silhouette[i],
                    edges.silhouette_edges(t as usize, r.facings(&mesh.triangles))
                );
                assert!(p.iter().all(|&e| border(e)), "pixel {i}: {p:?}");
                seen += p.len();
            }
        }
        assert!(seen > 10, "{seen}");
        // Every other triangle wound the other way: the same edges.
        let mut flipped = mesh.clone();
        for t in flipped.triangles.iter_mut().step_by(2) {
            t.swap(1, 2);
        }
        let (frame_flipped, _) = render_silhouettes(&flipped, &cam, 96);
        assert_eq!(frame_flipped.triangle, frame.triangle);
        assert_eq!(silhouette_pairs(&flipped, &frame_flipped), pairs);
        // Folded in two along x = 0, the right half under the left one
        // (facing away): the ridge's edges become silhouettes.
        let mut folded = mesh.clone();
        for p in &mut folded.positions {
            if p.x > 0.0 {
                (p.x, p.z) = (-0.3 * p.x, -2.0 * p.x);
            }
        }
        let (frame_folded, rf) = render_silhouettes(&folded, &cam, 96);
        let ridge = |(a, b): (u32, u32)| a % 13 == 6 && b % 13 == 6;
        let pairs_folded = silhouette_pairs(&folded, &frame_folded);
        assert!(pairs_folded.iter().flatten().any(|&e| ridge(e)), "no ridge edge seen");
        assert!(pairs_folded.iter().flatten().all(|&e| ridge(e) || border(e)));
        let facings: Vec<Facing> = rf.facings(&folded.triangles).iter().collect();
        assert!(facings.contains(&Facing::Back) && facings.contains(&Facing::Front));
        // Without the neighbours, no masks.
        let mut plain = Frame::default();
        plain.reset(96, 96);
        let m = cam.view_projection(1.0);
        let mut pv = vec![Projected::default(); mesh.vertex_count()];
        project_into(&mesh.positions, &m, 96, 96, &mut pv);
        Rasterizer::default().rasterize_into(&pv, &mesh.triangles, Cull::None, &mut plain);
        assert!(plain.silhouette.iter().all(|&m| m == 0));
        assert_eq!(plain.triangle, frame.triangle);
    }

    /// Triangles of up to the whole frame, in bands of a few rows each on
    /// several threads, and enough of them for several chunks: the
    /// reference's frame bit for bit.
    #[test]
    fn large_triangles_drawn_in_bands_equal_the_reference() {
        let (w, h) = (320, 240);
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let vertices: Vec<Projected> = (0..600)
            .map(|_| Projected {
                x: next() * 400.0 - 40.0,
                y: next() * 300.0 - 30.0,
                z: next() * 1.8 - 0.9,
                w: 0.5 + next(),
            })
            .collect();
        // Large triangles (three far-apart corners) and small ones, mixed.
        let triangles: Vec<[u32; 3]> = (0..300u32)
            .map(|i| {
                if i % 3 == 0 { [i, i + 1, i + 2] } else { [i, (i * 7) % 600, (i * 13 + 5) % 600] }
            })
            .collect();
        let mut reference = Frame::default();
        reference.reset(w, h);
        rasterize_reference(&vertices, &triangles, Cull::None, &mut reference);
        assert!(reference.triangle.iter().filter(|&&t| t != EMPTY).count() > 50_000);
        for threads in [1, 2, 5] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut fast = Frame::default();
            fast.reset(w, h);
            pool.install(|| {
                Rasterizer::default().rasterize_into(&vertices, &triangles, Cull::None, &mut fast);
            });
            assert_eq!(fast.triangle, reference.triangle, "{threads} threads");
            let bits = |f: &Frame| -> Vec<u32> {
                f.depth
                    .iter()
                    .map(|d| d.to_bits())
                    .chain(f.bary.iter().flat_map(|b| b.map(f32::to_bits)))
                    .collect()
            };
            assert_eq!(bits(&fast), bits(&reference), "{threads} threads");
        }
    }

    fn arb_soup() -> impl Strategy<Value = (Vec<Projected>, Vec<[u32; 3]>)> {
        // Few distinct depths and shared corners, so that ties, duplicates,
        // degenerate and off-screen triangles are common.
        let vertex =
            (-20.0f32..84.0, -20.0f32..70.0, 0usize..6, 0usize..4).prop_map(|(x, y, z, w)| {
                Projected {
                    x: (x * 4.0).round() / 4.0,
                    y: (y * 4.0).round() / 4.0,
                    z: [-1.5, -0.5, -0.0, 0.0, 0.25, 0.999_9][z],
                    w: [-1.0, 0.5, 1.0, 2.0][w],
                }
            });
        prop::collection::vec(vertex, 3..40).prop_flat_map(|v| {
            let n = v.len() as u32;
            let tris = prop::collection::vec([0..n, 0..n, 0..n], 1..120);
            (Just(v), tris)
        })
    }

    /// Every pixel centre of the frame whose three edge functions pass the
    /// fill rule, for a triangle of either orientation: no bounds at all.
    fn brute_force_coverage(s: [Snapped; 3], width: u32, height: u32) -> Vec<(i64, i64)> {
        let p = s.map(Snapped::point);
        let area = edge(p[0], p[1], p[2]);
        let [a, b, c] = if area > 0 { p } else { [p[0], p[2], p[1]] };
        let mut out = Vec::new();
        if area == 0 || s.contains(&Snapped::INVALID) {
            return out;
        }
        for y in 0..i64::from(height) {
            for x in 0..i64::from(width) {
                let q = (x * 256 + 128, y * 256 + 128);
                if edge(b, c, q) + bias(b, c) >= 0
                    && edge(c, a, q) + bias(c, a) >= 0
                    && edge(a, b, q) + bias(a, b) >= 0
                {
                    out.push((x, y));
                }
            }
        }
        out
    }

    proptest! {
        #[test]
        fn setup_bounds_keep_every_covered_pixel(
            corners in prop::array::uniform3((-3000i32..13000, -3000i32..10000)),
            small in any::<bool>(),
        ) {
            // 40 × 30 pixels, corners up to 12 px outside; half of the
            // triangles within 3 px of their first corner (most of those
            // cover one pixel centre or none).
            let s = corners.map(|(x, y)| {
                if small {
                    let (x0, y0) = corners[0];
                    Snapped { x: x0 + (x % 768), y: y0 + (y % 768) }
                } else {
                    Snapped { x, y }
                }
            });
            let mut got = Vec::new();
            if let Some(setup) = setup_snapped(s, 40, 30, Cull::None) {
                for_each_covered(&setup, |x, y| got.push((x, y)));
            }
            prop_assert_eq!(got, brute_force_coverage(s, 40, 30));
        }

        #[test]
        fn row_spans_are_the_covered_pixels(
            corners in prop::array::uniform3((-3000i32..13000, -3000i32..10000)),
            huge in prop::array::uniform3((-256_000_000i32..256_000_000, -256_000_000i32..256_000_000)),
            which in 0u32..3,
        ) {
            // Corners near the frame, one far off (the `i64` products at
            // their largest), or all three as far as `Snapped::of` lets them.
            let s: [Snapped; 3] = std::array::from_fn(|k| {
                let (x, y) = match which {
                    0 => corners[k],
                    1 if k == 0 => huge[0],
                    1 => corners[k],
                    _ => huge[k],
                };
                Snapped { x, y }
            });
            let mut got = Vec::new();
            if let Some(setup) = setup_snapped(s, 40, 30, Cull::None) {
                for y in setup.y0..=setup.y1 {
                    let (lo, hi) = row_span(&setup, y);
                    got.extend((lo..=hi).map(|x| (x, y)));
                }
            }
            prop_assert_eq!(got, brute_force_coverage(s, 40, 30));
        }

        #[test]
        fn lanes_cover_what_the_scalar_setup_covers(
            tris in prop::array::uniform8(prop::array::uniform3((-600i32..11000, -600i32..8200))),
            spread in prop::array::uniform8(0u32..4),
            back in any::<bool>(),
        ) {
            // Eight triangles of 40 × 30 pixels, each within 1, 2, 4 or 16 px
            // of its first corner, corners on a grid of 1/4 px so that pixel
            // centres fall exactly on edges and corners; some off screen.
            let corners: [[Snapped; 3]; LANES] = std::array::from_fn(|i| {
                let r = [256, 512, 1024, 4096][spread[i] as usize];
                let (x0, y0) = tris[i][0];
                tris[i].map(|(x, y)| {
                    let (x, y) = (x0 + x.rem_euclid(r), y0 + y.rem_euclid(r));
                    Snapped { x: x - x.rem_euclid(64), y: y - y.rem_euclid(64) }
                })
            });
            let cull = if back { Cull::Back } else { Cull::None };
            let pass = TrianglePass { snapped: &[], vertices: &[], keys: &[], width: 40, height: 30, cull };
            for (hit, c) in pass.small_lanes(&corners).iter().zip(&corners) {
                let p = c.map(Snapped::point);
                let culled = back && edge(p[0], p[1], p[2]) > 0;
                let expected = if culled { Vec::new() } else { brute_force_coverage(*c, 40, 30) };
                let extent = |f: fn(&Snapped) -> i32| {
                    c.iter().map(f).max().unwrap_or(0) - c.iter().map(f).min().unwrap_or(0)
                };
                let small = extent(|s| s.x) < SMALL && extent(|s| s.y) < SMALL;
                if hit.mask == LaneHit::SLOW {
                    // Only what the lanes cannot decide goes to the scalar path.
                    let s = setup_snapped(*c, 40, 30, cull);
                    let fits = s.is_some_and(|s| s.x1 - s.x0 <= 1 && s.y1 - s.y0 <= 1);
                    prop_assert!(!small || !fits);
                    continue;
                }
                let mut got = Vec::new();
                for k in 0..4 {
                    if hit.mask & (1 << k) != 0 {
                        got.push((i64::from(hit.x0 + (k & 1)), i64::from(hit.y0 + (k >> 1))));
                    }
                }
                got.sort_by_key(|&(x, y)| (y, x));
                prop_assert_eq!(got, expected);
            }
        }

        #[test]
        fn parallel_rasterizer_equals_the_reference_bit_for_bit(
            (vertices, triangles) in arb_soup(),
            back in any::<bool>(),
        ) {
            let cull = if back { Cull::Back } else { Cull::None };
            // 70 wide: a full batch of the resolve, then a short one whose
            // last lanes are past the row's end.
            let mut reference = Frame::default();
            reference.reset(70, 48);
            rasterize_reference(&vertices, &triangles, cull, &mut reference);
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut fast = Frame::default();
                fast.reset(70, 48);
                // A used rasterizer and a dirty frame of another size first.
                let mut r = Rasterizer::default();
                pool.install(|| {
                    let mut other = Frame::default();
                    other.reset(80, 80);
                    r.rasterize_into(&vertices, &triangles, cull, &mut other);
                    r.rasterize_into(&vertices, &triangles, cull, &mut fast);
                });
                prop_assert_eq!(&fast.triangle, &reference.triangle);
                prop_assert_eq!(&fast.corners, &reference.corners);
                // Every triangle's facing, on the lanes or not, in `i64`.
                let facing: Vec<Facing> = triangles
                    .iter()
                    .map(|t| Facing::of(t.map(|v| Snapped::of(&vertices[v as usize]))))
                    .collect();
                let got: Vec<Facing> = r.facings(&triangles).iter().collect();
                prop_assert_eq!(got, facing);
                let bits = |f: &Frame| -> Vec<u32> {
                    f.depth.iter().map(|d| d.to_bits()).chain(f.bary.iter().flat_map(|b| b.map(f32::to_bits))).collect()
                };
                prop_assert_eq!(bits(&fast), bits(&reference));
                // Every fragment's depth within its corners' (which the
                // occlusion test's bounds rely on).
                for (t, d) in fast.corners.iter().zip(&fast.depth) {
                    if t[0] != EMPTY {
                        let z = t.map(|v| vertices[v as usize].z);
                        let (lo, hi) = (z[0].min(z[1]).min(z[2]), z[0].max(z[1]).max(z[2]));
                        prop_assert!(*d >= lo && *d <= hi);
                    }
                }
            }
        }
    }
}
