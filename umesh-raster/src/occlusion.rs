//! The occlusion test of whole clusters of triangles, for the triangle
//! pass of [`Rasterizer::rasterize_occluded`](crate::Rasterizer::rasterize_occluded).
//!
//! At a million triangles on 512², about 40 % of a closed mesh's
//! triangles lie behind its front, and each still costs its setup and its
//! fragments' depth tests. The triangles are taken in runs of 128
//! consecutive ones; each run's world box is made once per pose
//! ([`EdgeMesh::bound_clusters`](crate::EdgeMesh::bound_clusters), as a
//! ray caster builds its BVH outside its forward pass) and projected per
//! view into the tiles it can touch and a depth no fragment of it can be
//! nearer than. The nearer half of the clusters is drawn first; then
//! each 8 × 8 tile's farthest key is found; then each other cluster is
//! drawn only if it could be nearer in one of its tiles. A fragment's depth is held within its triangle's
//! corners' depths (the rasterizer clamps it there), so a skipped cluster
//! has no fragment that would have won a pixel: the frame is the one every
//! triangle would have made, bit for bit, for any thread count. The
//! facings of the skipped triangles are worked out when asked
//! ([`Facings`]).

use crate::raster::{Big, Facing, Snapped, TrianglePass, chunk_len};
use glam::{DMat4, DVec3, DVec4, Mat4, Vec3};
use rayon::prelude::*;
use std::sync::atomic::Ordering;

/// Triangles per cluster: a multiple of the lanes that divides the
/// triangle pass's chunks.
pub(crate) const CLUSTER: usize = 128;

/// The side of the square tiles the occlusion test compares in, in pixels.
const TILE: usize = 8;

/// Runs of [`CLUSTER`] consecutive triangles, each with the distinct
/// vertices its triangles use (sorted, so that their loads run forward).
#[derive(Clone, Debug, Default)]
pub(crate) struct Clusters {
    /// Cluster `c`'s vertices are `vertices[start[c]..start[c + 1]]`.
    start: Vec<usize>,
    vertices: Vec<u32>,
}

impl Clusters {
    pub(crate) fn new(triangles: &[[u32; 3]]) -> Self {
        let mut start = vec![0];
        let mut vertices = Vec::with_capacity(triangles.len());
        let mut run = Vec::with_capacity(3 * CLUSTER);
        for c in triangles.chunks(CLUSTER) {
            run.clear();
            run.extend(c.iter().flatten());
            run.sort_unstable();
            run.dedup();
            vertices.extend_from_slice(&run);
            start.push(vertices.len());
        }
        Self { start, vertices }
    }

    pub(crate) fn len(&self) -> usize {
        self.start.len() - 1
    }

    fn vertices(&self, c: usize) -> &[u32] {
        &self.vertices[self.start[c]..self.start[c + 1]]
    }
}

/// The world boxes of an [`EdgeMesh`](crate::EdgeMesh)'s clusters of
/// triangles at one pose
/// ([`EdgeMesh::bound_clusters`](crate::EdgeMesh::bound_clusters)): what
/// [`Occluders`] bound each view's clusters with. Made once per pose, read
/// by every view of it.
#[derive(Clone, Debug, Default)]
pub struct ClusterBounds {
    /// Per cluster, its corners' minimum and maximum (`min > max`: no
    /// finite corner).
    boxes: Vec<[Vec3; 2]>,
}

impl ClusterBounds {
    /// The number of clusters bounded.
    #[must_use]
    pub fn len(&self) -> usize {
        self.boxes.len()
    }

    /// Whether no cluster is bounded (an empty mesh, or never made).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }
}

impl crate::EdgeMesh {
    /// The world box of each of the mesh's clusters of triangles at
    /// `positions`, into `out` (its memory reused). A position that is not
    /// finite is left out: its triangles have no fragments.
    ///
    /// # Panics
    /// When a triangle has a vertex beyond `positions`.
    pub fn bound_clusters(&self, positions: &[Vec3], out: &mut ClusterBounds) {
        let clusters = &self.clusters;
        out.boxes.resize(clusters.len(), [Vec3::ZERO; 2]);
        out.boxes.par_iter_mut().enumerate().with_min_len(64).for_each(|(c, b)| {
            let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
            for &v in clusters.vertices(c) {
                let p = positions[v as usize];
                if p.is_finite() {
                    (lo, hi) = (lo.min(p), hi.max(p));
                }
            }
            *b = [lo, hi];
        });
    }
}

/// The clusters' world boxes at the pose the vertices were projected from,
/// and the world → clip matrix they were projected with
/// ([`project_into`](crate::project_into)'s): what the occlusion test of
/// [`Rasterizer::rasterize_occluded`](crate::Rasterizer::rasterize_occluded)
/// bounds each cluster with.
#[derive(Clone, Copy, Debug)]
pub struct Occluders<'a> {
    /// [`EdgeMesh::bound_clusters`](crate::EdgeMesh::bound_clusters) of
    /// the positions.
    pub bounds: &'a ClusterBounds,
    /// The world → clip matrix.
    pub matrix: &'a Mat4,
}

/// A cluster's place in the occlusion test of one call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub(crate) enum State {
    /// Drawn in the first wave.
    Near,
    /// Drawn in the second wave unless hidden.
    Far,
    /// Not drawn: no fragment of it could win a pixel.
    Skipped,
}

/// The pixel tiles a cluster's fragments can lie in (inclusive: x0, x1,
/// y0, y1) and the ordered depth ([`crate::raster::ordered_depth`]) none
/// of them is nearer than.
#[derive(Clone, Copy, Debug)]
struct Bound {
    tiles: [u32; 4],
    depth: u32,
}

/// What a cluster's box says of it in one view.
#[derive(Clone, Copy, Debug)]
enum Seen {
    /// No fragment: off the frame, or beyond the far plane.
    Nothing,
    /// A corner at or behind the eye plane (or not finite): not bounded.
    Unbounded,
    /// Bounded on screen and in depth.
    Within(Bound),
}

/// `f32` rounding of `v` that is not above it.
fn f32_down(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) > v { f.next_down() } else { f }
}

/// What cluster box `b` says of its fragments in a `width × height` frame
/// through `m`.
fn seen(b: [Vec3; 2], m: &DMat4, width: u32, height: u32) -> Seen {
    let [lo, hi] = b.map(|c| c.as_dvec3());
    if lo.cmpgt(hi).any() {
        // No finite vertex: no fragment.
        return Seen::Nothing;
    }
    let (hw, hh) = (f64::from(width) * 0.5, f64::from(height) * 0.5);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let (mut z0, mut w0) = (f64::MAX, f64::MAX);
    // The largest magnitudes of the NDC coordinates.
    let (mut nx, mut ny, mut nz) = (0f64, 0f64, 0f64);
    for k in 0..8 {
        let p = DVec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        );
        let c = *m * p.extend(1.0);
        if !c.is_finite() || c.w <= 1e-6 {
            return Seen::Unbounded;
        }
        let n = c.truncate() / c.w;
        let (x, y) = (hw * (1.0 + n.x), hh * (1.0 - n.y));
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        (z0, w0) = (z0.min(n.z), w0.min(c.w));
        (nx, ny, nz) = (nx.max(n.x.abs()), ny.max(n.y.abs()), nz.max(n.z.abs()));
    }
    // How far `project`'s f32 arithmetic can put a vertex of the box from
    // where it lies: each clip coordinate is a sum of four products, within
    // a few units in the last place of their magnitudes' sum `a`, and the
    // division by w and the pixel scaling add a few more; `u` is 64 units,
    // a wide margin. The box is widened by that on screen and brought
    // nearer by it in depth.
    let big = lo.abs().max(hi.abs()).extend(1.0);
    let row = |r: usize| DVec4::new(m.x_axis[r], m.y_axis[r], m.z_axis[r], m.w_axis[r]).abs();
    let u = 64.0 * f64::from(f32::EPSILON);
    let (ax, ay, az, aw) = (row(0).dot(big), row(1).dot(big), row(2).dot(big), row(3).dot(big));
    let ndc = |a: f64, n: f64| u * ((a + n * aw) / w0 + n);
    let (ex, ey) = (hw * (ndc(ax, nx) + u * (1.0 + nx)), hh * (ndc(ay, ny) + u * (1.0 + ny)));
    let ez = ndc(az, nz);
    // A fragment's depth is below 1 (see `TrianglePass::fragment`).
    let z = z0 - ez;
    if z >= 1.0 {
        return Seen::Nothing;
    }
    // Pixel centres `p + 0.5` within the box widened by the slack and by
    // what snapping moves a vertex (at most 1/512 pixel; 1/256 here).
    let first = |v: f64, e: f64| (v - e - 0.5 - 1.0 / 256.0).ceil();
    let last = |v: f64, e: f64| (v + e - 0.5 + 1.0 / 256.0).floor();
    let (px0, px1) = (first(x0, ex).max(0.0), last(x1, ex).min(f64::from(width) - 1.0));
    let (py0, py1) = (first(y0, ey).max(0.0), last(y1, ey).min(f64::from(height) - 1.0));
    if px0 > px1 || py0 > py1 {
        return Seen::Nothing;
    }
    let tile = |p: f64| (p as usize / TILE) as u32;
    Seen::Within(Bound {
        tiles: [tile(px0), tile(px1), tile(py0), tile(py1)],
        depth: crate::raster::ordered_depth(f32_down(z)),
    })
}

/// The occlusion test's storage and its last call's decisions.
#[derive(Debug, Default)]
pub(crate) struct Occlusion {
    /// Per cluster, its [`State`] in the last call; empty when the call
    /// had no occlusion test.
    state: Vec<State>,
    bounds: Vec<Option<Bound>>,
    depths: Vec<u32>,
    /// Each tile's farthest ordered depth after the near wave.
    tiles: Vec<u32>,
}

impl Occlusion {
    /// No cluster skipped (a call without the test).
    pub(crate) fn clear(&mut self) {
        self.state.clear();
    }

    /// Rasterizes `triangles` into the pass's keys and their facings into
    /// `facing`, skipping the clusters that cannot win a pixel.
    pub(crate) fn run(
        &mut self,
        pass: &TrianglePass<'_>,
        (clusters, occluders): (&Clusters, Occluders<'_>),
        triangles: &[[u32; 3]],
        facing: &mut [Facing],
    ) {
        let n = clusters.len();
        let m = occluders.matrix.as_dmat4();
        let (width, height) = (pass.width, pass.height);
        self.bounds.resize(n, None);
        self.state.resize(n, State::Near);
        let boxes = &occluders.bounds.boxes;
        self.bounds
            .par_iter_mut()
            .zip(self.state.par_iter_mut())
            .enumerate()
            .with_min_len(64)
            .for_each(|(c, (b, s))| {
                (*b, *s) = match seen(boxes[c], &m, width, height) {
                    Seen::Nothing => (None, State::Skipped),
                    Seen::Unbounded => (None, State::Near),
                    Seen::Within(bound) => (Some(bound), State::Far),
                };
            });
        // The nearer half of the bounded clusters goes first.
        self.depths.clear();
        self.depths.extend(self.bounds.iter().flatten().map(|b| b.depth));
        if !self.depths.is_empty() {
            let half = self.depths.len() / 2;
            let median = *self.depths.select_nth_unstable(half).1;
            for (s, b) in self.state.iter_mut().zip(&self.bounds) {
                if b.is_some_and(|b| b.depth <= median) {
                    *s = State::Near;
                }
            }
        }
        wave(pass, (triangles, facing), (&mut self.state, &self.bounds), State::Near, None);
        // Each tile's farthest key, an empty pixel the farthest of all.
        let (w, h) = (width as usize, height as usize);
        let tw = w.div_ceil(TILE);
        self.tiles.resize(tw * h.div_ceil(TILE), 0);
        self.tiles.par_chunks_mut(tw).enumerate().for_each(|(ty, row)| {
            row.fill(0);
            for y in ty * TILE..(ty * TILE + TILE).min(h) {
                let keys = &pass.keys[y * w..][..w];
                for (far, keys) in row.iter_mut().zip(keys.chunks(TILE)) {
                    for k in keys {
                        *far = (*far).max((k.load(Ordering::Relaxed) >> 32) as u32);
                    }
                }
            }
        });
        let tiles = Some((&self.tiles[..], tw));
        wave(pass, (triangles, facing), (&mut self.state, &self.bounds), State::Far, tiles);
    }

    /// Triangles in skipped clusters, of `triangles` in all.
    pub(crate) fn skipped(&self, triangles: usize) -> usize {
        let skipped = |(c, s): (usize, &State)| {
            (*s == State::Skipped).then(|| CLUSTER.min(triangles - c * CLUSTER))
        };
        self.state.iter().enumerate().filter_map(skipped).sum()
    }

    /// The facings of the last call.
    pub(crate) fn facings<'a>(
        &'a self,
        stored: &'a [Facing],
        snapped: &'a [Snapped],
        triangles: &'a [[u32; 3]],
    ) -> Facings<'a> {
        Facings { stored, state: &self.state, snapped, triangles }
    }
}

/// The clusters in state `want` of `triangles` into the keys, in parallel
/// chunks; with `tiles` (each tile's farthest ordered depth, and the
/// number of tiles in a row), each cluster only if it could be nearer in
/// one of its tiles, and marked skipped if not.
fn wave(
    pass: &TrianglePass<'_>,
    (triangles, facing): (&[[u32; 3]], &mut [Facing]),
    (state, bounds): (&mut [State], &[Option<Bound>]),
    want: State,
    tiles: Option<(&[u32], usize)>,
) {
    let arch = pulp::Arch::new();
    let chunk = chunk_len(triangles.len());
    let per_chunk = chunk / CLUSTER;
    let facing = facing.par_chunks_mut(chunk);
    let states = state.par_chunks_mut(per_chunk).zip(bounds.par_chunks(per_chunk));
    let chunks = triangles.par_chunks(chunk).zip(facing).zip(states).enumerate();
    // The large triangles are drawn before the tiles read the keys: the
    // same tiles as with every triangle drawn in its chunk.
    pass.run_chunks(chunks, |(c, ((triangles, facing), (state, bounds))), big| {
        if state.contains(&want) {
            let first = (c * chunk) as u32;
            arch.dispatch(Wave { pass, first, triangles, facing, state, bounds, want, tiles, big });
        }
    });
}

/// One chunk of a wave, compiled for the CPU's instruction set.
struct Wave<'a> {
    pass: &'a TrianglePass<'a>,
    first: u32,
    triangles: &'a [[u32; 3]],
    facing: &'a mut [Facing],
    state: &'a mut [State],
    bounds: &'a [Option<Bound>],
    want: State,
    tiles: Option<(&'a [u32], usize)>,
    big: &'a mut Vec<Big>,
}

impl pulp::WithSimd for Wave<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Self { pass, first, triangles, facing, state, bounds, want, tiles, big } = self;
        let clusters = triangles.chunks(CLUSTER).zip(facing.chunks_mut(CLUSTER));
        for (k, ((triangles, facing), (state, bound))) in
            clusters.zip(state.iter_mut().zip(bounds)).enumerate()
        {
            if *state != want {
                continue;
            }
            if let (Some((tiles, tw)), Some(b)) = (tiles, bound) {
                let [x0, x1, y0, y1] = b.tiles.map(|t| t as usize);
                // Hidden: every key of every tile it touches is strictly
                // nearer (a tie in depth could still win on the id).
                let hidden = (y0..=y1)
                    .all(|ty| tiles[ty * tw + x0..=ty * tw + x1].iter().all(|&t| t < b.depth));
                if hidden {
                    *state = State::Skipped;
                    continue;
                }
            }
            pass.run(first + (k * CLUSTER) as u32, triangles, facing, big);
        }
    }
}

/// The [`Facing`] of every triangle of the last
/// [`Rasterizer`](crate::Rasterizer) call: kept for the triangles the
/// triangle pass set up, and worked out from their snapped corners, when
/// asked, for those the occlusion test skipped (the same value: the sign
/// of the same fixed-point area).
#[derive(Clone, Copy, Debug)]
pub struct Facings<'a> {
    stored: &'a [Facing],
    state: &'a [State],
    snapped: &'a [Snapped],
    triangles: &'a [[u32; 3]],
}

impl Facings<'_> {
    /// The facing of triangle `t`.
    ///
    /// # Panics
    /// When `t` is not a triangle of the call.
    #[inline(always)]
    #[must_use]
    pub fn get(&self, t: usize) -> Facing {
        if self.state.get(t / CLUSTER) == Some(&State::Skipped) {
            Facing::of(self.triangles[t].map(|v| self.snapped[v as usize]))
        } else {
            self.stored[t]
        }
    }

    /// The number of triangles.
    #[must_use]
    pub fn len(&self) -> usize {
        self.stored.len()
    }

    /// Whether the call had no triangles.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.stored.is_empty()
    }

    /// Every triangle's facing, in order.
    pub fn iter(&self) -> impl Iterator<Item = Facing> + '_ {
        (0..self.len()).map(|t| self.get(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cull, EdgeMesh, Frame, Projected, Rasterizer, project_into};
    use proptest::prelude::*;
    use umesh_core::{Camera, TriMesh, camera::DEFAULT_FOV, sample};

    /// A frame and every triangle's facing.
    type Drawn = (Frame, Vec<Facing>);

    /// `mesh` seen by `cam` at `size`², plain and with the occlusion test,
    /// on `threads` threads, and the number of triangles skipped.
    fn both(mesh: &TriMesh, cam: &Camera, size: u32, threads: usize) -> (Drawn, Drawn, usize) {
        let edges = EdgeMesh::new(mesh);
        let m = cam.view_projection(1.0);
        let mut pv = vec![Projected::default(); mesh.vertex_count()];
        project_into(&mesh.positions, &m, size, size, &mut pv);
        let mut bounds = ClusterBounds::default();
        edges.bound_clusters(&mesh.positions, &mut bounds);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let (mut r, mut plain, mut culled) =
                (Rasterizer::default(), Frame::default(), Frame::default());
            plain.reset(size, size);
            culled.reset(size, size);
            r.rasterize_with_silhouettes(&pv, &edges, Cull::None, &mut plain);
            let plain_facing: Vec<Facing> = r.facings(&mesh.triangles).iter().collect();
            assert_eq!(r.skipped_triangles(), 0);
            let occluders = Occluders { bounds: &bounds, matrix: &m };
            r.rasterize_occluded(&pv, &edges, occluders, Cull::None, &mut culled);
            let facing: Vec<Facing> = r.facings(&mesh.triangles).iter().collect();
            ((plain, plain_facing), (culled, facing), r.skipped_triangles())
        })
    }

    #[test]
    fn a_closed_sphere_skips_its_far_side_and_draws_the_same_frame() {
        let mesh = sample::noisy_sphere(64, 7);
        for (dir, radius) in [(Vec3::new(0.3, 0.5, 1.0), 1.2), (Vec3::new(-1.0, 0.2, 0.1), 0.7)] {
            let cam = Camera::framing(dir, radius, DEFAULT_FOV);
            for threads in [1, 3] {
                let (plain, culled, skipped) = both(&mesh, &cam, 128, threads);
                assert_eq!(plain, culled, "{dir}, {threads} threads");
                assert!(skipped > mesh.face_count() / 5, "{skipped} of {}", mesh.face_count());
            }
        }
    }

    #[test]
    fn an_eye_inside_or_near_the_mesh_bounds_what_it_can() {
        let mesh = sample::icosphere(30);
        // Inside the sphere (every face turned away, nothing behind the
        // eye bounded), and so near its surface that part of it lies
        // behind the eye plane.
        for eye in [Vec3::new(0.1, 0.0, 0.2), Vec3::new(0.0, 0.3, 1.05)] {
            let mut cam = Camera::look_at(eye, Vec3::ZERO, DEFAULT_FOV);
            (cam.near, cam.far) = (1e-3, 10.0);
            let (plain, culled, _) = both(&mesh, &cam, 64, 2);
            assert!(plain.0.triangle.iter().any(|&t| t != crate::EMPTY));
            assert_eq!(plain, culled, "eye {eye}");
        }
    }

    #[test]
    fn a_coplanar_copy_loses_on_its_id() {
        // A grid drawn twice over (the same depths), the second copy's
        // clusters after the first's: every pixel keeps the first copy.
        let grid = crate::raster::tests::grid(24);
        let triangles = [grid.triangles.as_slice(), &grid.triangles].concat();
        let mesh = TriMesh::new(grid.positions, triangles);
        let cam = Camera::look_at(Vec3::new(0.1, 0.2, 1.6), Vec3::ZERO, DEFAULT_FOV);
        let (plain, culled, _) = both(&mesh, &cam, 80, 2);
        assert_eq!(plain, culled);
        let half = (mesh.face_count() / 2) as u32;
        assert!(culled.0.triangle.iter().all(|&t| t == crate::EMPTY || t < half));
    }

    /// Clusters of small triangles around random centres (so that their
    /// boxes are small, as a tessellation's patches are), with some long
    /// slivers across them.
    fn arb_patches() -> impl Strategy<Value = TriMesh> {
        let triangle = (prop::array::uniform3(prop::array::uniform3(-1.0f32..1.0)), 0.0f32..1.0);
        let patch = (prop::array::uniform3(-1.0f32..1.0), 0.01f32..0.4);
        (prop::collection::vec(patch, 3..9), prop::collection::vec(triangle, CLUSTER * 9)).prop_map(
            |(patches, triangles)| {
                let mut positions = Vec::new();
                let mut faces = Vec::new();
                for (k, (corners, sliver)) in triangles.into_iter().enumerate() {
                    let (c, r) = patches[(k / CLUSTER) % patches.len()];
                    // One in twenty spans the whole scene.
                    let scale = if sliver < 0.05 { 1.0 } else { r };
                    let first = positions.len() as u32;
                    for p in corners {
                        positions.push(Vec3::from(c) * (1.0 - scale) + Vec3::from(p) * scale);
                    }
                    faces.push([first, first + 1, first + 2]);
                }
                TriMesh::new(positions, faces)
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn a_box_bounds_every_point_in_it(
            corners in prop::array::uniform2(prop::array::uniform3(-2.0f32..2.0)),
            at in prop::collection::vec(prop::array::uniform3(0.0f32..=1.0), 16),
            eye in prop::array::uniform3(-4.0f32..4.0),
        ) {
            let [a, b] = corners.map(Vec3::from);
            let (lo, hi) = (a.min(b), a.max(b));
            let mut cam = Camera::look_at(Vec3::from(eye), Vec3::ZERO, DEFAULT_FOV);
            cam.near = 0.05;
            let (size, m) = (64u32, cam.view_projection(1.0));
            let seen = seen([lo, hi], &m.as_dmat4(), size, size);
            // The box's corners and points inside it, as `project` puts
            // them.
            let corner = |k: usize| {
                Vec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), hi, lo)
            };
            let inside = at.iter().map(|t| lo + (hi - lo) * Vec3::from(*t));
            let points = (0..8).map(corner).chain(inside);
            for p in points {
                let q = crate::raster::project(p, &m, (32.0, 32.0));
                if q.w.is_nan() || q.w <= 1e-6 {
                    continue;
                }
                // The pixels whose centres lie within a snap of it.
                let reach = |c: f32| {
                    let snap = 1.0 / 512.0;
                    ((c - 0.5 - snap).ceil() as i64, (c - 0.5 + snap).floor() as i64)
                };
                let ((x0, x1), (y0, y1)) = (reach(q.x), reach(q.y));
                let on_frame = x1 >= 0 && x0 < 64 && y1 >= 0 && y0 < 64 && x0 <= x1 && y0 <= y1;
                match seen {
                    Seen::Nothing => prop_assert!(!on_frame || q.z >= 1.0, "{p} at {q:?}"),
                    Seen::Unbounded => {}
                    Seen::Within(b) => {
                        prop_assert!(crate::raster::ordered_depth(q.z) >= b.depth, "{p} at {q:?}");
                        let tile = |c: i64| (c.clamp(0, 63) as u32) / TILE as u32;
                        if on_frame {
                            prop_assert!(tile(x0) >= b.tiles[0] && tile(x1) <= b.tiles[1]);
                            prop_assert!(tile(y0) >= b.tiles[2] && tile(y1) <= b.tiles[3]);
                        }
                    }
                }
            }
        }

        #[test]
        fn occluded_frames_equal_the_plain_ones(
            mesh in arb_patches(),
            eye in prop::array::uniform3(-3.0f32..3.0),
            threads in 1usize..4,
        ) {
            let eye = Vec3::from(eye);
            prop_assume!(eye.length() > 0.1);
            let mut cam = Camera::look_at(eye, Vec3::ZERO, DEFAULT_FOV);
            cam.near = 0.05;
            let (plain, culled, _) = both(&mesh, &cam, 72, threads);
            prop_assert_eq!(plain, culled);
        }
    }
}
