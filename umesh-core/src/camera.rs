//! Perspective cameras and the view sets of training and evaluation.
//!
//! Cameras look at the origin of the normalized mesh (unit bounding-box
//! diagonal, so the mesh lies in the sphere of radius 1/2) from a distance
//! at which that sphere exactly fills the vertical field of view. Training
//! views sit on a Fibonacci sphere (even coverage, deterministic);
//! evaluation views are drawn uniformly at random from a seed and are kept
//! only if at least `min_angle` away from every training view, so no
//! evaluation image is a training image (docs/conventions.md).

use glam::{Mat4, Vec3};

/// A perspective look-at camera (right-handed, OpenGL clip conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub eye: Vec3,
    /// Point looked at.
    pub target: Vec3,
    /// Up hint.
    pub up: Vec3,
    /// Vertical field of view in radians.
    pub fov_y: f32,
    /// Near plane distance.
    pub near: f32,
    /// Far plane distance.
    pub far: f32,
}

/// Radius of the sphere that holds a normalized mesh.
pub const NORMALIZED_RADIUS: f32 = 0.5;

/// Default vertical field of view: 45°.
pub const DEFAULT_FOV: f32 = std::f32::consts::FRAC_PI_4;

impl Camera {
    /// A camera at `eye` looking at `target`; the up hint is +y unless the
    /// view is (nearly) vertical, then +z.
    #[must_use]
    pub fn look_at(eye: Vec3, target: Vec3, fov_y: f32) -> Self {
        let dir = (target - eye).normalize_or_zero();
        let up = if dir.y.abs() > 0.999 { Vec3::Z } else { Vec3::Y };
        let dist = eye.distance(target).max(1e-6);
        Self { eye, target, up, fov_y, near: dist * 0.05, far: dist * 4.0 }
    }

    /// A camera looking at the origin from direction `dir` (normalized
    /// internally) at the distance that frames a sphere of `radius`.
    #[must_use]
    pub fn framing(dir: Vec3, radius: f32, fov_y: f32) -> Self {
        let d = framing_distance(radius, fov_y);
        Self::look_at(dir.normalize() * d, Vec3::ZERO, fov_y)
    }

    /// Unit vector from the target towards the eye.
    #[must_use]
    pub fn direction(&self) -> Vec3 {
        (self.eye - self.target).normalize_or_zero()
    }

    /// World → clip transform for an image of aspect ratio `aspect` (w / h).
    #[must_use]
    pub fn view_projection(&self, aspect: f32) -> Mat4 {
        let f = (self.target - self.eye).normalize();
        let s = f.cross(self.up).normalize();
        let u = s.cross(f);
        let view = Mat4::from_cols_array_2d(&[
            [s.x, s.y, s.z, -s.dot(self.eye)],
            [u.x, u.y, u.z, -u.dot(self.eye)],
            [-f.x, -f.y, -f.z, f.dot(self.eye)],
            [0.0, 0.0, 0.0, 1.0],
        ])
        .transpose();
        let t = 1.0 / (self.fov_y * 0.5).tan();
        let (n, fa) = (self.near, self.far);
        let proj = Mat4::from_cols_array_2d(&[
            [t / aspect, 0.0, 0.0, 0.0],
            [0.0, t, 0.0, 0.0],
            [0.0, 0.0, (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)],
            [0.0, 0.0, -1.0, 0.0],
        ])
        .transpose();
        proj * view
    }
}

/// Distance at which a sphere of `radius` exactly fills a vertical field of
/// view `fov_y`.
#[must_use]
pub fn framing_distance(radius: f32, fov_y: f32) -> f32 {
    radius / (fov_y * 0.5).sin()
}

/// `count` unit directions on a Fibonacci sphere.
#[must_use]
pub fn fibonacci_directions(count: usize) -> Vec<Vec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
            let r = (1.0 - y * y).sqrt();
            let a = golden * i as f64;
            Vec3::new((r * a.cos()) as f32, y as f32, (r * a.sin()) as f32)
        })
        .collect()
}

/// Training views: cameras from [`fibonacci_directions`] framing the
/// normalized mesh.
#[must_use]
pub fn training_views(count: usize, fov_y: f32) -> Vec<Camera> {
    fibonacci_directions(count)
        .into_iter()
        .map(|d| Camera::framing(d, NORMALIZED_RADIUS, fov_y))
        .collect()
}

/// Evaluation views: `count` directions uniform on the sphere from `seed`,
/// each at least `min_angle` (radians) from every camera of `training`.
///
/// `None` when a million draws in a row find no such direction (an
/// impossible `min_angle` for the training set).
#[must_use]
pub fn evaluation_views(
    count: usize,
    seed: u64,
    training: &[Camera],
    min_angle: f32,
    fov_y: f32,
) -> Option<Vec<Camera>> {
    let mut rng = crate::SplitMix64::new(seed ^ 0x5851_f42d_4c95_7f2d);
    let mut next = || rng.unit();
    let cos_min = min_angle.cos();
    let dirs: Vec<Vec3> = training.iter().map(Camera::direction).collect();
    let mut out = Vec::with_capacity(count);
    let mut misses = 0u32;
    while out.len() < count {
        if misses == 1_000_000 {
            return None;
        }
        // Uniform on the sphere: z uniform in [−1, 1], azimuth uniform.
        let y = 2.0 * next() - 1.0;
        let a = std::f64::consts::TAU * next();
        let r = (1.0 - y * y).sqrt();
        let d = Vec3::new((r * a.cos()) as f32, y as f32, (r * a.sin()) as f32);
        if dirs.iter().all(|t| t.dot(d) < cos_min) {
            out.push(Camera::framing(d, NORMALIZED_RADIUS, fov_y));
            misses = 0;
        } else {
            misses += 1;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_puts_the_sphere_edge_on_the_frame() {
        let cam = Camera::framing(Vec3::Z, 0.5, DEFAULT_FOV);
        let m = cam.view_projection(1.0);
        // The tangent point of the sphere seen from the eye projects to y = ±1.
        let d = cam.eye.length();
        let t = 0.5 * 0.5 / d; // distance of the tangent circle's plane from the centre towards the eye
        let r = (0.25 - t * t).sqrt();
        let p = m.project_point3(Vec3::new(0.0, r, t));
        assert!((p.y - 1.0).abs() < 1e-4, "{p}");
    }

    #[test]
    fn fibonacci_directions_are_unit_and_spread() {
        let d = fibonacci_directions(48);
        assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-5));
        let mean: Vec3 = d.iter().copied().sum::<Vec3>() / 48.0;
        assert!(mean.length() < 0.05);
    }

    #[test]
    fn evaluation_views_avoid_training_views() {
        let train = training_views(48, DEFAULT_FOV);
        let eval = evaluation_views(16, 7, &train, 5f32.to_radians(), DEFAULT_FOV).unwrap();
        assert_eq!(eval.len(), 16);
        for e in &eval {
            for t in &train {
                assert!(e.direction().angle_between(t.direction()) >= 5f32.to_radians() - 1e-5);
            }
        }
        assert_eq!(
            Some(&eval),
            evaluation_views(16, 7, &train, 5f32.to_radians(), DEFAULT_FOV).as_ref()
        );
        assert_ne!(
            Some(&eval),
            evaluation_views(16, 8, &train, 5f32.to_radians(), DEFAULT_FOV).as_ref()
        );
    }

    #[test]
    fn many_views_are_found_and_impossible_angles_are_refused() {
        let train = training_views(48, DEFAULT_FOV);
        // More views than the old bound on total draws allowed.
        let many = evaluation_views(200_000, 0, &train, 5f32.to_radians(), DEFAULT_FOV).unwrap();
        assert_eq!(many.len(), 200_000);
        assert!(evaluation_views(1, 0, &train, 90f32.to_radians(), DEFAULT_FOV).is_none());
    }
}
