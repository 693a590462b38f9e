//! The hard rasterizer: projection, fixed-point edge functions with a
//! top-left fill rule and a z-buffer, into a caller-owned [`Frame`]. The
//! parallel path rasterizes triangles in any order into 64-bit visibility
//! keys (depth, then triangle id) by an atomic minimum, then resolves each
//! pixel's winner once; it equals the single-threaded reference bit for bit.
//!
//! Screen space: x to the right, y down, pixel `(x, y)` centred at
//! `(x + 0.5, y + 0.5)`. Vertices are snapped to 1/256 pixel; each edge
//! function is exact in `i64`, and a pixel centre exactly on an edge belongs
//! to the triangle for which that edge runs "downward" (or leftward when
//! horizontal) — the two triangles of a shared edge see it in opposite
//! directions, so exactly one of them owns it: no cracks, no double hits.
//! Triangles with a vertex at or behind the eye plane (`w ≤ 1e-6`) are
//! skipped (no near-plane clipping: cameras frame the mesh from outside).

use glam::{Mat4, Vec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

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
    let (hw, hh) = (width as f32 * 0.5, height as f32 * 0.5);
    out.par_iter_mut().zip(positions.par_iter()).with_min_len(4096).for_each(|(o, p)| {
        let c = *m * p.extend(1.0);
        let inv = 1.0 / c.w;
        *o = Projected {
            x: hw * (1.0 + c.x * inv),
            y: hh * (1.0 - c.y * inv),
            z: c.z * inv,
            w: c.w,
        };
    });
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
}

impl Frame {
    /// Resizes and clears the buffers (reusing their memory).
    pub fn reset(&mut self, width: u32, height: u32) {
        let n = (width * height) as usize;
        self.width = width;
        self.height = height;
        self.triangle.clear();
        self.triangle.resize(n, EMPTY);
        self.bary.clear();
        self.bary.resize(n, [0.0; 2]);
        self.depth.clear();
        self.depth.resize(n, 1.0);
    }
}

/// Reusable rasterizer storage: the snapped vertices and one visibility key
/// per pixel.
#[derive(Debug, Default)]
pub struct Rasterizer {
    snapped: Vec<Snapped>,
    keys: Vec<AtomicU64>,
}

impl Clone for Rasterizer {
    /// Storage only: a clone starts empty (the buffers are scratch).
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// A vertex snapped to fixed point, or [`Snapped::INVALID`] (behind the eye,
/// not finite, or too far off screen).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Snapped {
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
    /// The original corner index of each reordered corner.
    corner: [usize; 3],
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
    let mut corner = [0, 1, 2];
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
        corner.swap(1, 2);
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
    Some(Setup { p, corner, x0, x1, y0, y1 })
}

/// The corner order of [`setup_snapped`] (the one that makes the signed
/// area positive) of a valid triangle, without the rest of its setup.
#[inline(always)]
fn corner_order(s: [Snapped; 3]) -> [usize; 3] {
    let p = s.map(Snapped::point);
    if edge(p[0], p[1], p[2]) > 0 { [0, 1, 2] } else { [0, 2, 1] }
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

/// The floating-point side of a triangle: its corners in the setup's order,
/// and what every pixel's interpolants need. Coverage is decided in fixed
/// point; barycentrics come from the unsnapped positions so that they are
/// smooth in the vertex positions (the backward pass differentiates exactly
/// this).
struct Interp {
    vs: [Projected; 3],
    inv_area: f32,
}

impl Interp {
    /// `None` for a triangle of zero floating-point area.
    #[inline(always)]
    fn new(corner: [usize; 3], v: &[Projected; 3]) -> Option<Self> {
        let vs = [v[corner[0]], v[corner[1]], v[corner[2]]];
        let farea = fe(&vs[0], &vs[1], vs[2].x, vs[2].y);
        if farea == 0.0 {
            return None;
        }
        Some(Self { vs, inv_area: 1.0 / farea })
    }

    /// Linear barycentrics of the pixel centre `(x, y)` and its NDC depth.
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
        (l, d)
    }

    /// Perspective-correct weights `(b1, b2)` of the original corners 1 and 2.
    #[inline(always)]
    fn bary(&self, corner: [usize; 3], l: [f32; 3]) -> [f32; 2] {
        let vs = &self.vs;
        let q = [l[0] * (1.0 / vs[0].w), l[1] * (1.0 / vs[1].w), l[2] * (1.0 / vs[2].w)];
        let sum = q[0] + q[1] + q[2];
        let mut orig = [0f32; 3];
        for k in 0..3 {
            orig[corner[k]] = q[k] / sum;
        }
        [orig[1], orig[2]]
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

/// Rasterizes one triangle into the whole frame, in the order of the scalar
/// reference: a fragment wins if it is strictly nearer than what the pixel
/// holds.
fn raster_triangle(id: u32, s: &Setup, v: &[Projected; 3], width: usize, frame: &mut Frame) {
    let Some(ip) = Interp::new(s.corner, v) else { return };
    for_each_covered(s, |x, y| {
        let (l, d) = ip.at(x, y);
        let i = y as usize * width + x as usize;
        if d < frame.depth[i] && d >= -1.0 {
            frame.depth[i] = d;
            frame.triangle[i] = id;
            frame.bary[i] = ip.bary(s.corner, l);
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

/// No fragment.
const EMPTY_KEY: u64 = u64::MAX;

impl Rasterizer {
    /// Rasterizes `triangles` over projected vertices into `frame` (which
    /// must have been [`Frame::reset`]).
    ///
    /// Every pixel keeps its nearest fragment, and on a tie in depth the
    /// lower triangle id: the result equals [`rasterize_reference`]'s bit
    /// for bit, for any thread count. Triangles are rasterized in parallel
    /// into one 64-bit key per pixel (depth, then id) by an atomic minimum,
    /// which makes the order irrelevant; a last pass per pixel turns the
    /// winning key into the triangle id, barycentrics and depth. A triangle
    /// that covers no pixel centre costs its setup only.
    pub fn rasterize_into(
        &mut self,
        vertices: &[Projected],
        triangles: &[[u32; 3]],
        cull: Cull,
        frame: &mut Frame,
    ) {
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
        let keys = &self.keys[..n];
        keys.par_iter().with_min_len(8192).for_each(|k| k.store(EMPTY_KEY, Ordering::Relaxed));
        let snapped = &self.snapped;
        triangles.par_chunks(4096).enumerate().for_each(|(c, chunk)| {
            for (k, t) in chunk.iter().enumerate() {
                let sv = [snapped[t[0] as usize], snapped[t[1] as usize], snapped[t[2] as usize]];
                let Some(s) = setup_snapped(sv, width, height, cull) else { continue };
                let id = (c * 4096 + k) as u32;
                // The corners' floats are loaded only once a pixel is covered:
                // most sub-pixel triangles cover none.
                let mut ip = None;
                for_each_covered(&s, |x, y| {
                    let Some(ip) = ip.get_or_insert_with(|| {
                        let v = [
                            vertices[t[0] as usize],
                            vertices[t[1] as usize],
                            vertices[t[2] as usize],
                        ];
                        Interp::new(s.corner, &v)
                    }) else {
                        return;
                    };
                    let (_, d) = ip.at(x, y);
                    if (-1.0..1.0).contains(&d) {
                        let key = key(d, id);
                        let slot = &keys[y as usize * w + x as usize];
                        if key < slot.load(Ordering::Relaxed) {
                            slot.fetch_min(key, Ordering::Relaxed);
                        }
                    }
                });
            }
        });
        frame
            .triangle
            .par_chunks_mut(w)
            .zip(frame.bary.par_chunks_mut(w))
            .zip(frame.depth.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, ((tri, bary), depth))| {
                for x in 0..w {
                    let k = keys[y * w + x].load(Ordering::Relaxed);
                    let id = k as u32;
                    (tri[x], bary[x], depth[x]) = (EMPTY, [0.0; 2], 1.0);
                    if k == EMPTY_KEY {
                        continue;
                    }
                    let t = triangles[id as usize];
                    let sv =
                        [snapped[t[0] as usize], snapped[t[1] as usize], snapped[t[2] as usize]];
                    let v =
                        [vertices[t[0] as usize], vertices[t[1] as usize], vertices[t[2] as usize]];
                    // The key was written by this triangle, so it has a
                    // nonzero area and interpolants; the guard only keeps
                    // this panic-free.
                    let corner = corner_order(sv);
                    let Some(ip) = Interp::new(corner, &v) else { continue };
                    let (l, d) = ip.at(x as i64, y as i64);
                    tri[x] = id;
                    depth[x] = d;
                    bary[x] = ip.bary(corner, l);
                }
            });
    }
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
            raster_triangle(id as u32, &s, &v, width as usize, frame);
        }
    }
}

#[cfg(test)]
mod tests {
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
        fn parallel_rasterizer_equals_the_reference_bit_for_bit(
            (vertices, triangles) in arb_soup(),
            back in any::<bool>(),
        ) {
            let cull = if back { Cull::Back } else { Cull::None };
            let mut reference = Frame::default();
            reference.reset(64, 48);
            rasterize_reference(&vertices, &triangles, cull, &mut reference);
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut fast = Frame::default();
                fast.reset(64, 48);
                // A used rasterizer and a dirty frame of another size first.
                let mut r = Rasterizer::default();
                pool.install(|| {
                    let mut other = Frame::default();
                    other.reset(80, 80);
                    r.rasterize_into(&vertices, &triangles, cull, &mut other);
                    r.rasterize_into(&vertices, &triangles, cull, &mut fast);
                });
                prop_assert_eq!(&fast.triangle, &reference.triangle);
                let bits = |f: &Frame| -> Vec<u32> {
                    f.depth.iter().map(|d| d.to_bits()).chain(f.bary.iter().flat_map(|b| b.map(f32::to_bits))).collect()
                };
                prop_assert_eq!(bits(&fast), bits(&reference));
            }
        }
    }
}
