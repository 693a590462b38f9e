//! Eight `f32` lanes with element-wise arithmetic, for the per-pixel
//! passes that have no branches: written as plain loops over arrays, which
//! LLVM turns into SIMD on any x86-64 (SSE2: two 4-wide registers) without
//! `unsafe` or target features.

use std::ops::{Add, AddAssign, Mul, Neg, Sub};

/// Lanes per batch.
pub(crate) const LANES: usize = 8;

/// Eight `f32` values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct F8(pub [f32; LANES]);

impl F8 {
    /// Lane-wise `f(self, other)`.
    #[inline(always)]
    pub fn zip(self, other: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        let mut out = [0.0; LANES];
        for i in 0..LANES {
            out[i] = f(self.0[i], other.0[i]);
        }
        Self(out)
    }

    /// Lane-wise `f(self)`.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f32) -> f32) -> Self {
        let mut out = [0.0; LANES];
        for i in 0..LANES {
            out[i] = f(self.0[i]);
        }
        Self(out)
    }

    /// Lane-wise `1 / self`.
    #[inline(always)]
    pub fn recip(self) -> Self {
        self.map(|v| 1.0 / v)
    }

    /// Lane-wise square root.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f32::sqrt)
    }
}

impl Add for F8 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}

impl AddAssign for F8 {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl Sub for F8 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}

impl Mul for F8 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
}

impl Mul<f32> for F8 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f32) -> Self {
        self.map(|a| a * o)
    }
}

impl Neg for F8 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

/// Three lanes of 3-vectors, one component per [`F8`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct V8 {
    pub x: F8,
    pub y: F8,
    pub z: F8,
}

impl V8 {
    #[inline(always)]
    pub fn dot(self, o: Self) -> F8 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    #[inline(always)]
    pub fn scale(self, s: F8) -> Self {
        Self { x: self.x * s, y: self.y * s, z: self.z * s }
    }
}

impl Add for V8 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self { x: self.x + o.x, y: self.y + o.y, z: self.z + o.z }
    }
}

impl Sub for V8 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self { x: self.x - o.x, y: self.y - o.y, z: self.z - o.z }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_are_element_wise() {
        let a = F8([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        let b = F8([2.0; LANES]);
        assert_eq!((a * b - a + a * 0.5).0[3], 4.0 * 2.0 - 4.0 + 2.0);
        assert_eq!(a.recip().0[1], 0.5);
        assert_eq!((-a.sqrt()).0[3], -2.0);
        let v = V8 { x: a, y: b, z: F8::default() };
        assert_eq!(v.dot(v).0[0], 1.0 + 4.0);
    }
}
