//! Learning-rate schedules: step decay at milestones (the paper's
//! `lr_O ×= 0.8`, `lr_D ×= 0.95` at each subdivision, §4.1) and cosine
//! annealing to zero (the final displacement-only phase).

/// A learning rate as a function of the iteration.
#[derive(Clone, Debug, PartialEq)]
pub enum Schedule {
    /// The same rate throughout.
    Constant(f64),
    /// `base · factor^k`, `k` the number of milestones ≤ the iteration.
    StepDecay {
        /// Rate before the first milestone.
        base: f64,
        /// Multiplier applied at each milestone.
        factor: f64,
        /// Iterations at which the rate is multiplied, ascending.
        milestones: Vec<u32>,
    },
    /// `base · (1 + cos(π · (t − start) / length)) / 2` for `t` in
    /// `[start, start + length]`, `base` before and 0 after.
    Cosine {
        /// Rate at `start`.
        base: f64,
        /// First iteration of the annealing.
        start: u32,
        /// Iterations until the rate reaches 0.
        length: u32,
    },
}

impl Schedule {
    /// The rate at iteration `t`.
    #[must_use]
    pub fn at(&self, t: u32) -> f64 {
        match self {
            Schedule::Constant(lr) => *lr,
            Schedule::StepDecay { base, factor, milestones } => {
                let k = milestones.iter().filter(|&&m| m <= t).count();
                base * factor.powi(k as i32)
            }
            Schedule::Cosine { base, start, length } => {
                if t <= *start {
                    *base
                } else if t >= start + length || *length == 0 {
                    0.0
                } else {
                    let x = f64::from(t - start) / f64::from(*length);
                    base * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_offsets_schedule() {
        let s =
            Schedule::StepDecay { base: 2e-3, factor: 0.8, milestones: vec![50, 150, 400, 800] };
        assert_eq!(s.at(0), 2e-3);
        assert_eq!(s.at(49), 2e-3);
        assert!((s.at(50) - 1.6e-3).abs() < 1e-15);
        assert!((s.at(1599) - 2e-3 * 0.8f64.powi(4)).abs() < 1e-15);
    }

    #[test]
    fn cosine_anneals_to_zero() {
        let s = Schedule::Cosine { base: 1.0, start: 1400, length: 200 };
        assert_eq!(s.at(1000), 1.0);
        assert!((s.at(1500) - 0.5).abs() < 1e-12);
        assert_eq!(s.at(1600), 0.0);
        let mut last = f64::INFINITY;
        for t in 1400..=1600 {
            assert!(s.at(t) <= last);
            last = s.at(t);
        }
    }
}
