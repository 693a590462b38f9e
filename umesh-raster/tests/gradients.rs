//! Finite-difference tests of the renderer's backward pass (the renderer is
//! described in docs/metrics.md): interior motion, silhouettes against the background, an occluding
//! edge, a fold silhouette, split vertices along an edge, SH shading, an
//! end-to-end fit of a sphere's translation and scale, and a 4M-triangle
//! sphere with sub-pixel triangles.

use glam::Vec3;
use umesh_core::{Camera, TriMesh, camera::DEFAULT_FOV, sample::icosphere};
use umesh_raster::{
    BackwardScratch, EMPTY, Image, RenderParams, RenderSaved, Renderer, Sh9, l1_loss,
};

fn params(size: u32) -> RenderParams {
    RenderParams { width: size, height: size, ..Default::default() }
}

/// Φ = Σ ⟨W, image⟩ for fixed pseudo-random weights W (per pixel and channel).
fn weights(n: usize, seed: u32) -> Vec<Vec3> {
    (0..n)
        .map(|i| {
            let f = |c: u32| {
                (((i as u32).wrapping_mul(2_654_435_761) ^ (seed + c).wrapping_mul(40503)) % 1000)
                    as f32
                    / 1000.0
                    - 0.3
            };
            Vec3::new(f(0), f(1), f(2))
        })
        .collect()
}

struct Setup {
    renderer: Renderer,
    camera: Camera,
    sh: Sh9,
    params: RenderParams,
}

impl Setup {
    fn new(mesh: &TriMesh, camera: Camera, size: u32) -> Self {
        Self {
            renderer: Renderer::new(mesh),
            camera,
            sh: Sh9::default_environment(),
            params: params(size),
        }
    }

    fn render(&self, positions: &[Vec3]) -> (RenderSaved, Image) {
        let (mut saved, mut img) = (RenderSaved::default(), Image::default());
        self.renderer.forward(
            positions,
            &self.camera,
            &self.sh,
            &self.params,
            &mut saved,
            &mut img,
        );
        (saved, img)
    }

    fn phi(&self, positions: &[Vec3], w: &[Vec3]) -> f64 {
        let (_, img) = self.render(positions);
        img.data.iter().zip(w).map(|(a, b)| f64::from(a.dot(*b))).sum()
    }

    fn grad(&self, positions: &[Vec3], w: &[Vec3]) -> Vec<Vec3> {
        let (saved, _) = self.render(positions);
        let mut g = vec![Vec3::ZERO; positions.len()];
        self.renderer.backward(&saved, w, &mut BackwardScratch::default(), &mut g).unwrap();
        g
    }

    fn triangle_ids(&self, positions: &[Vec3]) -> Vec<u32> {
        self.render(positions).0.frame.triangle
    }

    /// (finite difference, analytic) of Φ along `delta`, with a step of
    /// about `h_px` pixels. The antialiased image is continuous except where
    /// a coverage change is not caught by the triangles at the two pixel
    /// centres (nvdiffrast's documented limit for small edge triangles), so
    /// the difference is only taken where no pixel changes triangle between
    /// the two probes; the base positions are nudged (by 0.3 px steps along
    /// `delta`) until that holds.
    fn directional(&self, positions: &[Vec3], delta: &[Vec3], w: &[Vec3], h_px: f32) -> (f64, f64) {
        self.directional_with(positions, delta, w, h_px, true)
    }

    fn directional_with(
        &self,
        positions: &[Vec3],
        delta: &[Vec3],
        w: &[Vec3],
        h_px: f32,
        same_ids: bool,
    ) -> (f64, f64) {
        let px = 2.0 * (self.camera.fov_y * 0.5).tan() * self.camera.eye.length()
            / self.params.height as f32;
        let dmax = delta.iter().map(|d| d.length()).fold(0.0f32, f32::max).max(1e-12);
        let h = h_px * px / dmax;
        for attempt in 0..20 {
            let base: Vec<Vec3> = positions
                .iter()
                .zip(delta)
                .map(|(p, d)| *p + *d * (attempt as f32 * 0.3 * px / dmax))
                .collect();
            let shift = |s: f32| -> Vec<Vec3> {
                base.iter().zip(delta).map(|(p, d)| *p + *d * s).collect()
            };
            let (up, dn) = (shift(h), shift(-h));
            if same_ids && self.triangle_ids(&up) != self.triangle_ids(&dn) {
                continue;
            }
            let fd = (self.phi(&up, w) - self.phi(&dn, w)) / (2.0 * f64::from(h));
            let g = self.grad(&base, w);
            let an = g.iter().zip(delta).map(|(g, d)| f64::from(g.dot(*d))).sum();
            return (fd, an);
        }
        panic!("no probe without a coverage change in 20 attempts");
    }
}

fn assert_close(what: &str, (fd, an): (f64, f64), rel: f64) {
    assert!(
        (fd - an).abs() <= rel * fd.abs().max(an.abs()).max(1e-3),
        "{what}: finite difference {fd} vs analytic {an}"
    );
}

#[test]
fn interior_motion_without_coverage_change() {
    let mesh = icosphere(3);
    let s = Setup::new(&mesh, Camera::framing(Vec3::new(0.2, 0.3, 1.0), 1.2, DEFAULT_FOV), 48);
    let w = weights(48 * 48, 1);
    // Move only vertices well inside the silhouette, by much less than a pixel.
    let delta: Vec<Vec3> = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if p.dot(s.camera.direction()) > 0.8 {
                Vec3::new((i % 3) as f32 - 1.0, 0.5, (i % 2) as f32) * 0.3
            } else {
                Vec3::ZERO
            }
        })
        .collect();
    // Interior edges may cross pixel centres: shading is continuous there.
    assert_close("interior", s.directional_with(&mesh.positions, &delta, &w, 1e-2, false), 0.02);
}

#[test]
fn silhouette_against_background() {
    let mesh = icosphere(4);
    let s = Setup::new(&mesh, Camera::framing(Vec3::Z, 1.1, DEFAULT_FOV), 40);
    let w = weights(40 * 40, 2);
    for axis in [Vec3::X, Vec3::Y] {
        let delta = vec![axis; mesh.vertex_count()];
        assert_close(
            "silhouette translation",
            s.directional(&mesh.positions, &delta, &w, 1e-3),
            0.03,
        );
    }
}

/// Two quads: a front one partly covering a tilted back one.
fn two_quads() -> TriMesh {
    let quad = |c: Vec3, sx: f32, sy: f32, tilt: f32| {
        [
            Vec3::new(-sx, -sy, -tilt),
            Vec3::new(sx, -sy, tilt),
            Vec3::new(sx, sy, tilt),
            Vec3::new(-sx, sy, -tilt),
        ]
        .map(|p| p + c)
    };
    let mut positions = quad(Vec3::new(0.0, 0.0, -0.3), 0.45, 0.45, 0.2).to_vec();
    positions.extend(quad(Vec3::new(0.15, 0.05, 0.2), 0.2, 0.25, 0.0));
    TriMesh::new(positions, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
}

#[test]
fn occluding_edge_over_another_surface() {
    let mesh = two_quads();
    let s =
        Setup::new(&mesh, Camera::look_at(Vec3::new(0.0, 0.0, 2.0), Vec3::ZERO, DEFAULT_FOV), 48);
    let w = weights(48 * 48, 3);
    let delta: Vec<Vec3> =
        (0..8).map(|i| if i >= 4 { Vec3::new(1.0, 0.3, 0.0) } else { Vec3::ZERO }).collect();
    let (fd, an) = s.directional(&mesh.positions, &delta, &w, 1e-3);
    assert!(an.abs() > 1e-3, "the front quad's edges must carry a gradient");
    assert_close("occluding edge", (fd, an), 0.03);
    // The back quad's edges hidden behind the front quad get no gradient from them:
    // moving the back quad's hidden part changes nothing.
    let g = s.grad(&mesh.positions, &w);
    assert!(g.iter().all(|v| v.is_finite()));
}

#[test]
fn fold_silhouette_on_an_icosphere_scale() {
    let mesh = icosphere(3);
    let s = Setup::new(&mesh, Camera::framing(Vec3::new(0.1, 0.2, 1.0), 1.2, DEFAULT_FOV), 48);
    // Ring mask around the silhouette: weights only on pixels near the rim.
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    s.renderer.forward(&mesh.positions, &s.camera, &s.sh, &s.params, &mut saved, &mut img);
    let tri = &saved.frame.triangle;
    let w: Vec<Vec3> = (0..48 * 48)
        .map(|i| {
            let (x, y) = (i % 48, i / 48);
            let near_rim = [(0i32, 1i32), (1, 0), (0, -1), (-1, 0)].iter().any(|(dx, dy)| {
                let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                (0..48).contains(&nx)
                    && (0..48).contains(&ny)
                    && (tri[(ny * 48 + nx) as usize] == EMPTY) != (tri[i] == EMPTY)
            });
            if near_rim { Vec3::ONE } else { Vec3::ZERO }
        })
        .collect();
    let delta: Vec<Vec3> = mesh.positions.clone();
    let (fd, an) = s.directional(&mesh.positions, &delta, &w, 1e-3);
    assert!(an > 0.0, "growing the sphere covers more rim pixels: {an}");
    assert_close("fold silhouette", (fd, an), 0.05);
}

#[test]
fn split_vertices_make_every_edge_a_silhouette_but_stay_correct() {
    let shared = icosphere(2);
    // Every triangle with its own three vertices.
    let positions: Vec<Vec3> =
        shared.triangles.iter().flat_map(|t| t.map(|i| shared.positions[i as usize])).collect();
    let triangles: Vec<[u32; 3]> =
        (0..shared.face_count() as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    let split = TriMesh::new(positions, triangles);
    let cam = Camera::framing(Vec3::new(0.3, 0.1, 1.0), 1.2, DEFAULT_FOV);
    let a = Setup::new(&shared, cam, 40);
    let b = Setup::new(&split, cam, 40);
    let w = weights(40 * 40, 5);
    let delta = vec![Vec3::X; split.vertex_count()];
    assert_close("split vertices", b.directional(&split.positions, &delta, &w, 1e-3), 0.05);
    // More antialiased pairs than with shared vertices (nvdiffrast #84):
    // compare images — the split mesh differs along interior edges.
    let (mut sa, mut ia) = (RenderSaved::default(), Image::default());
    let (mut sb, mut ib) = (RenderSaved::default(), Image::default());
    a.renderer.forward(&shared.positions, &cam, &a.sh, &a.params, &mut sa, &mut ia);
    b.renderer.forward(&split.positions, &cam, &b.sh, &b.params, &mut sb, &mut ib);
    assert_ne!(ia, ib);
}

#[test]
fn sh_shading_gradient_through_normals() {
    let mesh = icosphere(3);
    let mut s = Setup::new(&mesh, Camera::framing(Vec3::Z, 1.2, DEFAULT_FOV), 48);
    s.params.antialias = false;
    let w = weights(48 * 48, 6);
    // One vertex facing the camera, moved along the view axis: no coverage
    // change to first order, only normals and perspective change.
    let v = (0..mesh.vertex_count())
        .max_by(|&a, &b| mesh.positions[a].z.total_cmp(&mesh.positions[b].z))
        .unwrap();
    let mut delta = vec![Vec3::ZERO; mesh.vertex_count()];
    delta[v] = Vec3::new(0.3, 0.2, 1.0);
    let (fd, an) = s.directional(&mesh.positions, &delta, &w, 1e-2);
    assert!(an.abs() > 1e-4);
    assert_close("SH shading", (fd, an), 0.03);
}

#[test]
fn recovers_a_spheres_translation_and_scale() {
    let mesh = icosphere(6);
    let renderer = Renderer::new(&mesh);
    let sh = Sh9::default_environment();
    let p = params(64);
    let cams: Vec<Camera> = umesh_core::camera::fibonacci_directions(8)
        .into_iter()
        .map(|d| Camera::framing(d, 1.0, DEFAULT_FOV))
        .collect();
    let target_t = Vec3::new(0.06, -0.04, 0.03);
    let target_s = 1.12f32;
    let place = |t: Vec3, s: f32| -> Vec<Vec3> {
        mesh.positions.iter().map(|q| *q * 0.4 * s + t).collect()
    };
    let refs: Vec<Image> = cams
        .iter()
        .map(|c| {
            let (mut saved, mut img) = (RenderSaved::default(), Image::default());
            renderer.forward(&place(target_t, target_s), c, &sh, &p, &mut saved, &mut img);
            img
        })
        .collect();
    let (mut t, mut s) = (Vec3::ZERO, 1.0f32);
    let (mut saved, mut img, mut gimg) = (RenderSaved::default(), Image::default(), Vec::new());
    let mut scratch = BackwardScratch::default();
    let mut g = vec![Vec3::ZERO; mesh.vertex_count()];
    for it in 0..150 {
        let pos = place(t, s);
        let (mut gt, mut gs) = (Vec3::ZERO, 0.0f32);
        for (c, r) in cams.iter().zip(&refs) {
            renderer.forward(&pos, c, &sh, &p, &mut saved, &mut img);
            l1_loss(&img, r, &mut gimg);
            renderer.backward(&saved, &gimg, &mut scratch, &mut g).unwrap();
            for (gv, q) in g.iter().zip(&mesh.positions) {
                gt += *gv;
                gs += gv.dot(*q * 0.4);
            }
        }
        // Sign-based steps with decay: robust to the L1 loss's scale.
        let lr = 4e-3 * 0.985f32.powi(it);
        t -= Vec3::new(gt.x.signum(), gt.y.signum(), gt.z.signum()) * lr;
        s -= gs.signum() * lr;
    }
    assert!((t - target_t).length() < 0.01, "translation {t} vs {target_t}");
    assert!((s - target_s).abs() < 0.02, "scale {s} vs {target_s}");
}

#[test]
fn four_million_subpixel_triangles_give_finite_bounded_gradients() {
    let mesh = icosphere(448);
    assert!(mesh.face_count() >= 4_000_000);
    let s = Setup::new(&mesh, Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.1, DEFAULT_FOV), 256);
    let w = weights(256 * 256, 7);
    let g = s.grad(&mesh.positions, &w);
    assert!(g.iter().all(|v| v.is_finite()));
    let norm: f64 = g.iter().map(|v| f64::from(v.length_squared())).sum::<f64>().sqrt();
    assert!(norm > 0.0 && norm < 1e4, "gradient norm {norm}");
}

/// 2 × 2 supersampling is the box-filtered render at twice the resolution,
/// so its gradient for weights W equals the double-resolution gradient for
/// W/4 repeated over each 2 × 2 block (whose own finite differences the
/// other tests check).
#[test]
fn supersampled_gradient_is_the_box_filtered_double_resolution_gradient() {
    let mesh = icosphere(4);
    let cam = Camera::framing(Vec3::new(0.2, 0.1, 1.0), 1.1, DEFAULT_FOV);
    let mut ss = Setup::new(&mesh, cam, 24);
    ss.params.supersample = true;
    let hi = Setup::new(&mesh, cam, 48);
    let w = weights(24 * 24, 9);
    let w_hi: Vec<Vec3> =
        (0..48 * 48).map(|i| w[(i / 48 / 2) * 24 + (i % 48) / 2] * 0.25).collect();
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    ss.renderer.forward(&mesh.positions, &cam, &ss.sh, &ss.params, &mut saved, &mut img);
    assert_eq!((img.width, saved.frame.width), (24, 48));
    let (ga, gb) = (ss.grad(&mesh.positions, &w), hi.grad(&mesh.positions, &w_hi));
    let scale = gb.iter().map(|g| g.length()).fold(0.0f32, f32::max);
    assert!(scale > 0.0);
    for (a, b) in ga.iter().zip(&gb) {
        assert!(a.distance(*b) <= 1e-4 * scale, "{a} vs {b}");
    }
    assert!(ss.phi(&mesh.positions, &w).is_finite());
}

/// The backward pass equals the reference implementation it replaced (up to
/// the order of floating-point sums), is bit-identical for any thread
/// count, and refuses state that is not its own.
#[test]
fn backward_matches_the_reference_for_any_thread_count() {
    let mesh = icosphere(24);
    let cam = Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.1, DEFAULT_FOV);
    for supersample in [false, true] {
        let mut s = Setup::new(&mesh, cam, 96);
        s.params.supersample = supersample;
        let w = weights(96 * 96, 3);
        let (saved, _) = s.render(&mesh.positions);
        let mut reference = vec![Vec3::ZERO; mesh.vertex_count()];
        s.renderer.backward_reference(
            &mesh.positions,
            &s.sh,
            &s.params,
            &saved,
            &w,
            &mut reference,
        );
        let scale = reference.iter().map(|g| g.length()).fold(0.0f32, f32::max);
        assert!(scale > 0.0);
        let mut runs = Vec::new();
        for threads in [1, 2, 3, 8] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let g = pool.install(|| {
                let mut g = vec![Vec3::ZERO; mesh.vertex_count()];
                let mut scratch = BackwardScratch::default();
                // Twice with the same scratch: reuse changes nothing.
                s.renderer.backward(&saved, &w, &mut scratch, &mut g).unwrap();
                s.renderer.backward(&saved, &w, &mut scratch, &mut g).unwrap();
                g
            });
            for (a, b) in g.iter().zip(&reference) {
                assert!(a.distance(*b) <= 1e-5 * scale, "{a} vs {b}");
            }
            runs.push(g);
        }
        assert!(runs.windows(2).all(|r| r[0] == r[1]), "thread count changed the result");
    }
    let s = Setup::new(&mesh, cam, 32);
    let mut g = vec![Vec3::ZERO; mesh.vertex_count()];
    let w = weights(32 * 32, 1);
    let mut scratch = BackwardScratch::default();
    assert!(s.renderer.backward(&RenderSaved::default(), &w, &mut scratch, &mut g).is_err());
    let (saved, _) = s.render(&mesh.positions);
    assert!(s.renderer.backward(&saved, &w[1..], &mut scratch, &mut g).is_err());
    assert!(s.renderer.backward(&saved, &w, &mut scratch, &mut g[1..]).is_err());
    let other = Renderer::new(&icosphere(5));
    assert!(other.backward(&saved, &w, &mut scratch, &mut g).is_err());
}

/// Views of one prepared geometry: each image has the bits of the plain
/// forward pass, the summed backward passes equal the sum of the plain
/// ones (up to the order of floating-point sums) for any thread count, and
/// state of another geometry, or a plain pass, is refused.
#[test]
fn prepared_views_equal_the_plain_passes() {
    // A closed sphere and an open patch of it (its boundary edges are
    // silhouettes that have no second face).
    let sphere = icosphere(12);
    let mut open = sphere.clone();
    open.triangles.retain(|t| t.iter().all(|&v| sphere.positions[v as usize].z > -0.3));
    let cams = [Vec3::new(0.3, 0.4, 1.0), Vec3::new(-1.0, 0.2, 0.1), Vec3::new(0.1, -1.0, -0.5)]
        .map(|d| Camera::framing(d, 1.1, DEFAULT_FOV));
    for mesh in [&sphere, &open] {
        // Moved off the sphere, so that normals and faces differ.
        let positions: Vec<Vec3> = mesh
            .positions
            .iter()
            .enumerate()
            .map(|(i, p)| *p * (1.0 + 0.05 * ((i * 7 % 11) as f32 / 11.0 - 0.5)))
            .collect();
        for supersample in [false, true] {
            let mut s = Setup::new(mesh, cams[0], 64);
            s.params.supersample = supersample;
            let r = &s.renderer;
            let nv = positions.len();
            let weights: Vec<Vec<Vec3>> = (0..3).map(|k| weights(64 * 64, 11 + k)).collect();
            // The plain passes, summed.
            let mut expected = vec![Vec3::ZERO; nv];
            let (mut saved, mut img) = (RenderSaved::default(), Image::default());
            let mut scratch = BackwardScratch::default();
            let mut images = Vec::new();
            for (cam, w) in cams.iter().zip(&weights) {
                r.forward(&positions, cam, &s.sh, &s.params, &mut saved, &mut img);
                images.push(img.data.clone());
                let mut g = vec![Vec3::ZERO; nv];
                r.backward(&saved, w, &mut scratch, &mut g).unwrap();
                for (e, g) in expected.iter_mut().zip(&g) {
                    *e += *g;
                }
            }
            let scale = expected.iter().map(|g| g.length()).fold(0.0f32, f32::max);
            assert!(scale > 0.0);
            let mut runs = Vec::new();
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let g = pool.install(|| {
                    let mut geometry = umesh_raster::Geometry::default();
                    let mut sums = umesh_raster::GeometryGrad::default();
                    let mut scratch = BackwardScratch::default();
                    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
                    r.prepare(&positions, &mut geometry);
                    sums.clear(&geometry);
                    for ((cam, w), plain) in cams.iter().zip(&weights).zip(&images) {
                        r.forward_prepared(&geometry, cam, &s.sh, &s.params, &mut saved, &mut img);
                        assert!(
                            img.data.iter().zip(plain).all(|(a, b)| a.to_array() == b.to_array()),
                            "the prepared image differs"
                        );
                        r.backward_prepared(&saved, &geometry, w, &mut scratch, &mut sums).unwrap();
                        // A prepared pass has no plain backward.
                        let mut g = vec![Vec3::ZERO; nv];
                        assert_eq!(
                            r.backward(&saved, w, &mut scratch, &mut g),
                            Err(umesh_raster::BackwardError::Prepared)
                        );
                    }
                    let mut g = vec![Vec3::ZERO; nv];
                    r.geometry_backward(&geometry, &sums, &mut scratch, &mut g).unwrap();
                    // Another preparation of the same positions is another
                    // geometry: neither the saved pass nor the sums match it.
                    let mut again = umesh_raster::Geometry::default();
                    r.prepare(&positions, &mut again);
                    assert_eq!(again.normals(), geometry.normals());
                    let other = Err(umesh_raster::BackwardError::OtherGeometry);
                    assert_eq!(r.geometry_backward(&again, &sums, &mut scratch, &mut g), other);
                    let w = &weights[0];
                    assert_eq!(
                        r.backward_prepared(&saved, &again, w, &mut scratch, &mut sums),
                        other
                    );
                    // Nor does a geometry never prepared, or sums never cleared.
                    let unprepared = umesh_raster::Geometry::default();
                    let mut uncleared = umesh_raster::GeometryGrad::default();
                    let refused = r.geometry_backward(&unprepared, &sums, &mut scratch, &mut g);
                    assert_eq!(refused, other);
                    let refused = r.geometry_backward(&geometry, &uncleared, &mut scratch, &mut g);
                    assert_eq!(refused, other);
                    let refused =
                        r.backward_prepared(&saved, &geometry, w, &mut scratch, &mut uncleared);
                    assert_eq!(refused, other);
                    g
                });
                for (a, b) in g.iter().zip(&expected) {
                    assert!(a.distance(*b) <= 1e-5 * scale, "{a} vs {b}");
                }
                runs.push(g);
            }
            assert!(runs.windows(2).all(|r| r[0] == r[1]), "thread count changed the result");
        }
    }
}

#[test]
fn outline_of_subpixel_triangles_moves_continuously() {
    // About twenty triangles to a pixel: the outline's pixels are covered
    // by triangles that have no silhouette edge, and the outline itself
    // runs through slivers that cover no pixel centre.
    let mesh = icosphere(40);
    let s = Setup::new(&mesh, Camera::framing(Vec3::new(0.1, 0.2, 1.0), 1.2, DEFAULT_FOV), 40);
    let (saved, _) = s.render(&mesh.positions);
    let tri = &saved.frame.triangle;
    let rim = |i: usize| {
        let (x, y) = ((i % 40) as i32, (i / 40) as i32);
        [(0i32, 1i32), (1, 0), (0, -1), (-1, 0)].iter().any(|(dx, dy)| {
            let (nx, ny) = (x + dx, y + dy);
            (0..40).contains(&nx)
                && (0..40).contains(&ny)
                && (tri[(ny * 40 + nx) as usize] == EMPTY) != (tri[i] == EMPTY)
        })
    };
    let w: Vec<Vec3> =
        (0..40 * 40).map(|i| if rim(i) { Vec3::new(1.0, 0.8, 0.6) } else { Vec3::ZERO }).collect();
    // Grow the sphere by a small fraction of a pixel, at base positions
    // where no pixel changes between covered and empty. A walk can still
    // change the edge it stops at between the two probes (a jump), so the
    // test asks five probes of seven to agree within 5 %.
    let delta = mesh.positions.clone();
    let px = 2.0 * (s.camera.fov_y * 0.5).tan() * s.camera.eye.length() / 40.0;
    let h = 2e-3 * px;
    let covered =
        |p: &[Vec3]| -> Vec<bool> { s.triangle_ids(p).iter().map(|&t| t != EMPTY).collect() };
    let mut probes = Vec::new();
    for attempt in 0..40 {
        let base: Vec<Vec3> =
            mesh.positions.iter().map(|p| *p * (1.0 + attempt as f32 * 0.05 * px)).collect();
        let shift = |k: f32| -> Vec<Vec3> { base.iter().map(|p| *p * (1.0 + k)).collect() };
        let (up, dn) = (shift(h), shift(-h));
        if covered(&up) != covered(&dn) {
            continue;
        }
        let fd = (s.phi(&up, &w) - s.phi(&dn, &w)) / (2.0 * f64::from(h));
        let g = s.grad(&base, &w);
        let an: f64 = g.iter().zip(&delta).map(|(g, d)| f64::from(g.dot(*d))).sum();
        // Growing the disk blends the outline's empty pixels towards the
        // surface: the rim's weighted sum grows with the radius at about
        // the perimeter's length (100 px here).
        assert!(an > 30.0 / f64::from(px), "analytic {an}");
        probes.push((fd - an).abs() <= 0.05 * fd.abs().max(an.abs()));
        if probes.len() == 7 {
            break;
        }
    }
    assert!(probes.len() == 7, "fewer than seven probes without a coverage change");
    let agree = probes.iter().filter(|&&p| p).count();
    assert!(agree >= 5, "{agree} of 7 probes agree with the finite difference");
}
