//! First-order optimizers over one flat parameter tensor.
//!
//! [`UniformAdam`] is large-steps' `AdamUniform` (Nicolet et al. 2021,
//! public code, largesteps 0.2.2):
//!
//! ```text
//! t  ← t + 1
//! m₁ ← β₁m₁ + (1 − β₁)g          m₂ ← β₂m₂ + (1 − β₂)g²
//! m̂₁ = m₁ / (1 − β₁ᵗ)            m̂₂ = m₂ / (1 − β₂ᵗ)
//! u  ← u − lr · m̂₁ / (1e-8 + max(√m̂₂))
//! ```
//!
//! with **one** maximum over every entry of the tensor, so the step keeps
//! the gradient's direction (a uniform rescaling), which is what makes the
//! Laplacian reparameterization work. [`Adam`] is Kingma & Ba's per-entry
//! version, for comparison.

/// An optimizer over a flat parameter slice.
pub trait Optimizer {
    /// One update of `params` from the gradient `grads`.
    ///
    /// # Panics
    /// When the lengths differ from the optimizer's.
    fn step(&mut self, params: &mut [f64], grads: &[f64]);
    /// The learning rate.
    fn lr(&self) -> f64;
    /// Sets the learning rate (for schedules).
    fn set_lr(&mut self, lr: f64);
    /// Steps taken.
    fn steps(&self) -> u32;
    /// The moments and step count, to continue later.
    fn state(&self) -> OptimizerState;
    /// Continues from `state`; `false` (and nothing changed) when its
    /// length is not the optimizer's.
    fn restore(&mut self, state: &OptimizerState) -> bool;
}

/// What an optimizer needs to continue exactly where it stopped.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerState {
    /// Steps taken.
    pub t: u32,
    /// First moments.
    pub m1: Vec<f64>,
    /// Second moments.
    pub m2: Vec<f64>,
}

impl Moments {
    fn export(&self) -> OptimizerState {
        OptimizerState { t: self.t, m1: self.m1.clone(), m2: self.m2.clone() }
    }

    fn import(&mut self, s: &OptimizerState) -> bool {
        if s.m1.len() != self.m1.len() || s.m2.len() != self.m2.len() {
            return false;
        }
        self.t = s.t;
        self.m1.clone_from(&s.m1);
        self.m2.clone_from(&s.m2);
        true
    }
}

/// Moment estimates shared by both optimizers.
#[derive(Clone, Debug, PartialEq)]
struct Moments {
    lr: f64,
    betas: (f64, f64),
    t: u32,
    m1: Vec<f64>,
    m2: Vec<f64>,
}

impl Moments {
    fn new(len: usize, lr: f64, betas: (f64, f64)) -> Self {
        assert!(lr >= 0.0 && lr.is_finite(), "learning rate must be finite and ≥ 0, got {lr}");
        assert!(
            (0.0..1.0).contains(&betas.0) && (0.0..1.0).contains(&betas.1),
            "betas must be in [0, 1)"
        );
        Self { lr, betas, t: 0, m1: vec![0.0; len], m2: vec![0.0; len] }
    }

    /// Updates the moments; returns the bias corrections `(1 − β₁ᵗ, 1 − β₂ᵗ)`.
    fn update(&mut self, grads: &[f64]) -> (f64, f64) {
        assert_eq!(grads.len(), self.m1.len(), "gradient length");
        self.t += 1;
        let (b1, b2) = self.betas;
        for ((m1, m2), &g) in self.m1.iter_mut().zip(&mut self.m2).zip(grads) {
            *m1 = b1 * *m1 + (1.0 - b1) * g;
            *m2 = b2 * *m2 + (1.0 - b2) * g * g;
        }
        let t = self.t as i32;
        (1.0 - b1.powi(t), 1.0 - b2.powi(t))
    }
}

/// UniformAdam (Nicolet et al. 2021).
#[derive(Clone, Debug, PartialEq)]
pub struct UniformAdam {
    state: Moments,
    last_max: f64,
}

impl UniformAdam {
    /// An optimizer for `len` parameters with β = (0.9, 0.999).
    #[must_use]
    pub fn new(len: usize, lr: f64) -> Self {
        Self::with_betas(len, lr, (0.9, 0.999))
    }

    /// An optimizer with explicit betas.
    ///
    /// # Panics
    /// When `lr` is negative or not finite, or a beta is outside [0, 1).
    #[must_use]
    pub fn with_betas(len: usize, lr: f64, betas: (f64, f64)) -> Self {
        Self { state: Moments::new(len, lr, betas), last_max: 0.0 }
    }

    /// `max(√m̂₂)` of the last step (large-steps' reference reports it).
    #[must_use]
    pub fn last_max_sqrt_m2(&self) -> f64 {
        self.last_max
    }

    /// The first and second moment estimates (before bias correction).
    #[must_use]
    pub fn moments(&self) -> (&[f64], &[f64]) {
        (&self.state.m1, &self.state.m2)
    }

    /// Resizes the state for a parameter tensor that grew (new entries get
    /// zero moments), as when micro-vertices are added at a subdivision.
    pub fn resize(&mut self, len: usize) {
        self.state.m1.resize(len, 0.0);
        self.state.m2.resize(len, 0.0);
    }
}

impl Optimizer for UniformAdam {
    fn step(&mut self, params: &mut [f64], grads: &[f64]) {
        assert_eq!(params.len(), grads.len(), "parameter and gradient lengths");
        let (c1, c2) = self.state.update(grads);
        // max √(v / c₂) = √(max v / c₂), bit for bit: the division by
        // c₂ > 0 and the square root round correctly, so neither reverses
        // an order.
        let max = (self.state.m2.iter().fold(0.0f64, |m, &v| m.max(v)) / c2).sqrt();
        self.last_max = max;
        let scale = self.state.lr / (1e-8 + max);
        for (p, m1) in params.iter_mut().zip(&self.state.m1) {
            *p -= scale * (m1 / c1);
        }
    }

    fn lr(&self) -> f64 {
        self.state.lr
    }

    fn set_lr(&mut self, lr: f64) {
        self.state.lr = lr;
    }

    fn steps(&self) -> u32 {
        self.state.t
    }

    fn state(&self) -> OptimizerState {
        self.state.export()
    }

    fn restore(&mut self, state: &OptimizerState) -> bool {
        self.state.import(state)
    }
}

/// Adam (Kingma & Ba 2015) with ε = 1e-8, per-entry normalization.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    state: Moments,
}

impl Adam {
    /// An optimizer for `len` parameters with β = (0.9, 0.999).
    #[must_use]
    pub fn new(len: usize, lr: f64) -> Self {
        Self { state: Moments::new(len, lr, (0.9, 0.999)) }
    }
}

impl Optimizer for Adam {
    fn step(&mut self, params: &mut [f64], grads: &[f64]) {
        assert_eq!(params.len(), grads.len(), "parameter and gradient lengths");
        let (c1, c2) = self.state.update(grads);
        let lr = self.state.lr;
        for ((p, m1), m2) in params.iter_mut().zip(&self.state.m1).zip(&self.state.m2) {
            *p -= lr * (m1 / c1) / ((m2 / c2).sqrt() + 1e-8);
        }
    }

    fn lr(&self) -> f64 {
        self.state.lr
    }

    fn set_lr(&mut self, lr: f64) {
        self.state.lr = lr;
    }

    fn steps(&self) -> u32 {
        self.state.t
    }

    fn state(&self) -> OptimizerState {
        self.state.export()
    }

    fn restore(&mut self, state: &OptimizerState) -> bool {
        self.state.import(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_adam_keeps_the_gradient_direction() {
        // With constant gradients the step is a uniform scaling of g.
        let g = vec![1.0, -2.0, 4.0];
        let mut p = vec![0.0; 3];
        let mut opt = UniformAdam::new(3, 0.5);
        opt.step(&mut p, &g);
        // t = 1: m̂₁ = g, √m̂₂ = |g|, max = 4: p = −0.5 g / 4.
        for (a, b) in p.iter().zip(&g) {
            assert!((a + 0.5 * b / (4.0 + 1e-8)).abs() < 1e-15);
        }
    }

    #[test]
    fn adam_normalizes_each_entry() {
        let mut p = vec![0.0; 2];
        let mut opt = Adam::new(2, 0.1);
        opt.step(&mut p, &[1e-3, -10.0]);
        assert!((p[0] + 0.1).abs() < 1e-4 && (p[1] - 0.1).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn a_restored_optimizer_continues_exactly() {
        for uniform in [true, false] {
            let make = || -> Box<dyn Optimizer> {
                if uniform {
                    Box::new(UniformAdam::new(3, 0.1))
                } else {
                    Box::new(Adam::new(3, 0.1))
                }
            };
            let grads = |k: u32| [f64::from(k).sin(), -1.0, 0.5 * f64::from(k)];
            let (mut a, mut pa) = (make(), vec![0.0; 3]);
            for k in 0..5 {
                a.step(&mut pa, &grads(k));
            }
            let (mut b, mut pb) = (make(), pa.clone());
            assert!(b.restore(&a.state()));
            assert!(!b.restore(&OptimizerState { t: 1, m1: vec![0.0; 2], m2: vec![0.0; 2] }));
            for k in 5..9 {
                a.step(&mut pa, &grads(k));
                b.step(&mut pb, &grads(k));
            }
            assert_eq!(pa, pb);
        }
    }

    #[test]
    fn resized_state_starts_at_zero() {
        let mut opt = UniformAdam::new(2, 0.1);
        let mut p = vec![0.0; 2];
        opt.step(&mut p, &[1.0, 1.0]);
        opt.resize(3);
        assert_eq!(opt.moments().0[2], 0.0);
        let mut p = vec![0.0; 3];
        opt.step(&mut p, &[1.0, 1.0, 1.0]);
        assert_eq!(opt.steps(), 2);
    }
}
