//! Diffuse environment lighting with 9 spherical-harmonics coefficients
//! (Ramamoorthi & Hanrahan 2001, *An Efficient Representation for
//! Irradiance Environment Maps*).
//!
//! Directions are y-up world directions. An equirectangular map is read
//! with row 0 at the top (+y), `θ = π (row + 0.5) / H` from +y and azimuth
//! `φ = 2π (col + 0.5) / W` measured from +z towards +x:
//! `d = (sin θ sin φ, cos θ, sin θ cos φ)`. Each texel is weighted by its
//! solid angle `(cos(πy/H) − cos(π(y+1)/H)) · 2π/W`, so a constant map of 1
//! projects to `L₀₀ = 4π·Y₀₀` and gives `E = π` everywhere.

use crate::lanes::{F8, LANES, V8};
use glam::Vec3;

/// SH basis constants in the order L00, L1−1, L10, L11, L2−2, L2−1, L20, L21, L22.
const Y: [f32; 5] = [0.282_095, 0.488_603, 1.092_548, 0.315_392, 0.546_274];
/// Irradiance constants (Â_l · Y).
const C1: f32 = 0.429_043;
const C2: f32 = 0.511_664;
const C3: f32 = 0.743_125;
const C4: f32 = 0.886_227;
const C5: f32 = 0.247_708;

/// Nine RGB coefficients of an environment's radiance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sh9(pub [Vec3; 9]);

/// The nine basis functions at unit direction `d` (SH axes: the
/// Ramamoorthi–Hanrahan z is our y, so x = d.z, y = d.x, z = d.y).
fn basis(d: Vec3) -> [f32; 9] {
    let (x, y, z) = sh_axes(d);
    [
        Y[0],
        Y[1] * y,
        Y[1] * z,
        Y[1] * x,
        Y[2] * x * y,
        Y[2] * y * z,
        Y[3] * (3.0 * z * z - 1.0),
        Y[2] * x * z,
        Y[4] * (x * x - y * y),
    ]
}

/// World (y-up) direction to the (x, y, z) of the SH formulas (z-up).
fn sh_axes(d: Vec3) -> (f32, f32, f32) {
    (d.z, d.x, d.y)
}

/// The unit direction of equirectangular texel centre `(col, row)`.
#[must_use]
pub fn equirect_direction(col: f32, row: f32, width: u32, height: u32) -> Vec3 {
    let theta = std::f32::consts::PI * row / height as f32;
    let phi = std::f32::consts::TAU * col / width as f32;
    Vec3::new(theta.sin() * phi.sin(), theta.cos(), theta.sin() * phi.cos())
}

impl Sh9 {
    /// Projects an equirectangular radiance map (`width × height`, row-major,
    /// row 0 at the top) onto the SH basis with per-texel solid angles.
    ///
    /// # Panics
    /// When `texels.len() != width · height`.
    #[must_use]
    pub fn project_equirect(texels: &[Vec3], width: u32, height: u32) -> Self {
        assert_eq!(texels.len(), (width * height) as usize, "texel count");
        let mut acc = [glam::DVec3::ZERO; 9];
        let pi = std::f64::consts::PI;
        for row in 0..height {
            let t0 = pi * f64::from(row) / f64::from(height);
            let t1 = pi * f64::from(row + 1) / f64::from(height);
            let solid = (t0.cos() - t1.cos()) * std::f64::consts::TAU / f64::from(width);
            for col in 0..width {
                let l = texels[(row * width + col) as usize];
                if !l.is_finite() {
                    continue;
                }
                let d = equirect_direction(col as f32 + 0.5, row as f32 + 0.5, width, height);
                for (a, y) in acc.iter_mut().zip(basis(d)) {
                    *a += l.as_dvec3() * (f64::from(y) * solid);
                }
            }
        }
        Sh9(acc.map(|a| a.as_vec3()))
    }

    /// A constant environment of radiance `l`.
    #[must_use]
    pub fn constant(l: Vec3) -> Self {
        let mut c = [Vec3::ZERO; 9];
        c[0] = l * (4.0 * std::f32::consts::PI * Y[0]);
        Sh9(c)
    }

    /// The built-in environment: a bright sky above, a dim warm ground
    /// below, and a soft key light from the upper front right, projected
    /// from a 128 × 64 map and scaled so that the brightest irradiance is π
    /// (a white diffuse surface then peaks at 1).
    #[must_use]
    pub fn default_environment() -> Self {
        let (w, h) = (128u32, 64u32);
        let key = Vec3::new(0.5, 0.7, 0.5).normalize();
        let texels: Vec<Vec3> = (0..h)
            .flat_map(|row| {
                (0..w).map(move |col| {
                    let d = equirect_direction(col as f32 + 0.5, row as f32 + 0.5, w, h);
                    let sky = Vec3::new(0.55, 0.65, 0.8) * (0.6 + 0.4 * d.y.max(0.0));
                    let ground = Vec3::new(0.35, 0.3, 0.25);
                    let base = if d.y >= 0.0 { sky } else { ground };
                    base + Vec3::new(1.0, 0.95, 0.85) * (8.0 * d.dot(key).max(0.0).powi(16))
                })
            })
            .collect();
        Self::project_equirect(&texels, w, h).normalized()
    }

    /// This environment scaled so that its largest irradiance over the
    /// sphere (sampled) is π; an environment without light is returned as is.
    #[must_use]
    pub fn normalized(self) -> Self {
        let dirs = umesh_core::camera::fibonacci_directions(2048);
        let peak = dirs.iter().map(|&d| self.irradiance(d).max_element()).fold(0.0f32, f32::max);
        if peak > 0.0 && peak.is_finite() {
            let s = std::f32::consts::PI / peak;
            Sh9(self.0.map(|c| c * s))
        } else {
            self
        }
    }

    /// Irradiance `E(n)` for unit normal `n` (RGB).
    #[must_use]
    #[inline]
    pub fn irradiance(&self, n: Vec3) -> Vec3 {
        let (x, y, z) = sh_axes(n);
        let l = &self.0;
        l[8] * (C1 * (x * x - y * y)) + l[6] * (C3 * z * z) + l[0] * C4 - l[6] * C5
            + (l[4] * (x * y) + l[7] * (x * z) + l[5] * (y * z)) * (2.0 * C1)
            + (l[3] * x + l[1] * y + l[2] * z) * (2.0 * C2)
    }

    /// `E(n)` and its Jacobian rows `∂E/∂n_x, ∂E/∂n_y, ∂E/∂n_z` (each RGB),
    /// with respect to the world (y-up) components of `n`.
    #[must_use]
    pub fn irradiance_with_gradient(&self, n: Vec3) -> (Vec3, [Vec3; 3]) {
        (self.irradiance(n), self.irradiance_gradient(n))
    }

    /// [`Sh9::irradiance`] of eight normals at once (world axes), with the
    /// same operations in the same order per channel.
    #[inline(always)]
    pub(crate) fn irradiance_lanes(&self, n: V8) -> V8 {
        let l = &self.0;
        // SH (x, y, z) = world (z, x, y).
        let (x, y, z) = (n.z, n.x, n.y);
        let c = |f: fn(&Vec3) -> f32| l.each_ref().map(f);
        V8 {
            x: irradiance_channel(c(|v| v.x), x, y, z),
            y: irradiance_channel(c(|v| v.y), x, y, z),
            z: irradiance_channel(c(|v| v.z), x, y, z),
        }
    }

    /// `∇ₙ (w · E(n))` for eight normals at once (world axes), `w` an RGB
    /// weight per lane: the Jacobian of [`Sh9::irradiance_gradient`]
    /// contracted with `w`, without forming it.
    #[inline(always)]
    pub(crate) fn weighted_gradient_lanes(&self, w: V8, n: V8) -> V8 {
        let l = &self.0;
        let s = |k: usize| w.x * l[k].x + w.y * l[k].y + w.z * l[k].z;
        // SH (x, y, z) = world (z, x, y).
        let (x, y, z) = (n.z, n.x, n.y);
        let (s1, s2, s3, s4, s5, s6, s7, s8) = (s(1), s(2), s(3), s(4), s(5), s(6), s(7), s(8));
        let gx = (x * s8 + y * s4 + z * s7) * (2.0 * C1) + s3 * (2.0 * C2);
        let gy = (x * s4 + z * s5 - y * s8) * (2.0 * C1) + s1 * (2.0 * C2);
        let gz = z * s6 * (2.0 * C3) + (x * s7 + y * s5) * (2.0 * C1) + s2 * (2.0 * C2);
        V8 { x: gy, y: gz, z: gx }
    }

    /// The Jacobian rows of [`Sh9::irradiance_with_gradient`] alone.
    #[must_use]
    #[inline]
    pub fn irradiance_gradient(&self, n: Vec3) -> [Vec3; 3] {
        let (x, y, z) = sh_axes(n);
        let l = &self.0;
        let dx = l[8] * (2.0 * C1 * x) + (l[4] * y + l[7] * z) * (2.0 * C1) + l[3] * (2.0 * C2);
        let dy = l[8] * (-2.0 * C1 * y) + (l[4] * x + l[5] * z) * (2.0 * C1) + l[1] * (2.0 * C2);
        let dz = l[6] * (2.0 * C3 * z) + (l[7] * x + l[5] * y) * (2.0 * C1) + l[2] * (2.0 * C2);
        // SH (x, y, z) = world (z, x, y).
        [dy, dz, dx]
    }
}

/// One channel of [`Sh9::irradiance_lanes`] (SH axes, coefficients `k`).
#[inline(always)]
fn irradiance_channel(k: [f32; 9], x: F8, y: F8, z: F8) -> F8 {
    let a = (x * x - y * y) * C1 * k[8] + z * C3 * z * k[6] + F8([k[0] * C4; LANES])
        - F8([k[6] * C5; LANES]);
    a + (x * y * k[4] + x * z * k[7] + y * z * k[5]) * (2.0 * C1)
        + (x * k[3] + y * k[1] + z * k[2]) * (2.0 * C2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_environment_gives_pi() {
        let texels = vec![Vec3::ONE; 64 * 32];
        let sh = Sh9::project_equirect(&texels, 64, 32);
        assert!((sh.0[0].x - 4.0 * std::f32::consts::PI * 0.282_095).abs() < 1e-3);
        for d in umesh_core::camera::fibonacci_directions(50) {
            assert!(
                (sh.irradiance(d).x - std::f32::consts::PI).abs() < 2e-3,
                "{}",
                sh.irradiance(d)
            );
        }
        assert!(
            (Sh9::constant(Vec3::ONE).irradiance(Vec3::X).y - std::f32::consts::PI).abs() < 1e-3
        );
    }

    /// Brute-force cosine-weighted irradiance of an equirectangular map.
    fn brute_force(texels: &[Vec3], w: u32, h: u32, n: Vec3) -> Vec3 {
        let mut e = glam::DVec3::ZERO;
        for row in 0..h {
            let t0 = std::f64::consts::PI * f64::from(row) / f64::from(h);
            let t1 = std::f64::consts::PI * f64::from(row + 1) / f64::from(h);
            let solid = (t0.cos() - t1.cos()) * std::f64::consts::TAU / f64::from(w);
            for col in 0..w {
                let d = equirect_direction(col as f32 + 0.5, row as f32 + 0.5, w, h);
                let c = f64::from(d.dot(n).max(0.0));
                e += texels[(row * w + col) as usize].as_dvec3() * (c * solid);
            }
        }
        e.as_vec3()
    }

    #[test]
    fn projection_matches_brute_force_on_smooth_maps() {
        // A smooth map (band-limited-ish): SH-9 irradiance is then within 1 %.
        let (w, h) = (128u32, 64u32);
        let texels: Vec<Vec3> = (0..h)
            .flat_map(|r| {
                (0..w).map(move |c| {
                    let d = equirect_direction(c as f32 + 0.5, r as f32 + 0.5, w, h);
                    Vec3::new(1.0 + 0.5 * d.y, 1.0 + 0.3 * d.x * d.z, 0.8 + 0.4 * d.z * d.z)
                })
            })
            .collect();
        let sh = Sh9::project_equirect(&texels, w, h);
        for n in umesh_core::camera::fibonacci_directions(40) {
            let (a, b) = (sh.irradiance(n), brute_force(&texels, w, h, n));
            assert!(((a - b) / b).abs().max_element() < 0.01, "{n}: {a} vs {b}");
        }
    }

    #[test]
    fn gradient_matches_differences() {
        let sh = Sh9::default_environment();
        for n in umesh_core::camera::fibonacci_directions(10) {
            let (_, g) = sh.irradiance_with_gradient(n);
            for axis in 0..3 {
                let mut d = Vec3::ZERO;
                d[axis] = 1e-3;
                let fd = (sh.irradiance(n + d) - sh.irradiance(n - d)) / 2e-3;
                assert!(
                    (fd - g[axis]).abs().max_element() < 1e-2 * (1.0 + g[axis].abs().max_element())
                );
            }
        }
    }

    #[test]
    fn lane_gradient_is_the_contracted_jacobian() {
        let sh = Sh9::default_environment();
        let dirs = umesh_core::camera::fibonacci_directions(8);
        let w: Vec<Vec3> =
            (0..8).map(|i| Vec3::new(0.3 - 0.1 * i as f32, 0.5, -0.2 * i as f32)).collect();
        let lanes = |f: &dyn Fn(usize) -> f32| crate::lanes::F8(std::array::from_fn(f));
        let wl = V8 { x: lanes(&|i| w[i].x), y: lanes(&|i| w[i].y), z: lanes(&|i| w[i].z) };
        let nl =
            V8 { x: lanes(&|i| dirs[i].x), y: lanes(&|i| dirs[i].y), z: lanes(&|i| dirs[i].z) };
        let g = sh.weighted_gradient_lanes(wl, nl);
        for i in 0..8 {
            let jac = sh.irradiance_gradient(dirs[i]);
            let want = Vec3::new(w[i].dot(jac[0]), w[i].dot(jac[1]), w[i].dot(jac[2]));
            let got = Vec3::new(g.x.0[i], g.y.0[i], g.z.0[i]);
            assert!(got.distance(want) <= 1e-5 * (1.0 + want.length()), "{got} vs {want}");
        }
    }
}
