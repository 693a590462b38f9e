//! Gains of every face at every level: thresholds and budgets to level
//! assignments.

use umesh_core::{EdgeTopology, NONE, TriMesh, micro::decimated_triangles_per_face};
use umesh_subdiv::repair_levels_on;

/// Micro-triangles of a legal level assignment: per face, its level's count
/// less the triangles its decimated edges (a neighbour one level lower)
/// make degenerate — what the tessellation holds.
///
/// # Panics
/// When `levels` does not have one entry per face of `edges`' mesh.
#[must_use]
pub fn micro_face_count(edges: &EdgeTopology, levels: &[u8]) -> usize {
    assert_eq!(edges.face_edges.len(), levels.len(), "one level per face");
    let neighbours = edges.face_neighbours();
    levels
        .iter()
        .zip(&neighbours)
        .map(|(&l, nb)| {
            let mut mask = 0u8;
            for (k, &g) in nb.iter().enumerate() {
                if g != NONE && levels[g as usize] < l {
                    mask |= 1 << k;
                }
            }
            decimated_triangles_per_face(l, mask)
        })
        .sum()
}

/// The thresholds where an assignment over `cuts` can change: `-∞`, then
/// just above each finite cut, ascending.
#[must_use]
pub fn thresholds(cuts: impl IntoIterator<Item = f32>) -> Vec<f32> {
    let mut cuts: Vec<f32> = cuts.into_iter().filter(|c| c.is_finite()).collect();
    cuts.sort_by(f32::total_cmp);
    cuts.dedup();
    let mut out = vec![f32::NEG_INFINITY];
    out.extend(cuts.into_iter().map(f32::next_up));
    out
}

/// The index of the threshold whose `count` is nearest to `target`, for a
/// count that falls as the threshold rises along `thresholds` (bisection:
/// the first at or below the target, or the one before it if nearer; the
/// one at or below on a tie).
///
/// # Panics
/// When `thresholds` is empty.
pub fn nearest(thresholds: &[f32], target: usize, count: impl Fn(f32) -> usize) -> usize {
    assert!(!thresholds.is_empty(), "at least one threshold");
    let (mut lo, mut hi) = (0usize, thresholds.len());
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if count(thresholds[mid]) > target {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let at = lo.min(thresholds.len() - 1);
    let nearer_before = at > 0
        && count(thresholds[at - 1]).abs_diff(target) < count(thresholds[at]).abs_diff(target);
    if nearer_before { at - 1 } else { at }
}

/// A level assignment picked by a threshold.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The threshold `τ` (`-∞`: no face stops below the top level).
    pub threshold: f32,
    /// One level per base face (legal).
    pub levels: Vec<u8>,
    /// Micro-triangles of that assignment.
    pub micro_faces: usize,
}

/// A micro-face budget that no threshold meets.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BudgetError {
    /// The nearest assignments are further than the tolerance.
    #[error(
        "no level assignment of this base mesh (levels 0..={max_level}) has {target} micro-faces within {tolerance_percent} %: the nearest have {below} and {above}"
    )]
    Unreachable {
        /// The budget.
        target: usize,
        /// The tolerance, in percent.
        tolerance_percent: f64,
        /// Top level.
        max_level: u8,
        /// The largest count at or below the budget (the smallest one there is
        /// when every count is above).
        below: usize,
        /// The smallest count above the budget (the largest one there is when
        /// every count is below).
        above: usize,
    },
}

/// Micro-triangles that level `k + 1` adds to a face at level `k`.
fn added(k: usize) -> f64 {
    3.0 * 4f64.powi(k as i32)
}

/// Per face, the gain of each level `1..=max_level` over the one below.
#[derive(Clone, Debug, PartialEq)]
pub struct GainTable {
    max_level: u8,
    gain: crate::Gain,
    /// Face-major: face f's gain of level ℓ at `f · max_level + ℓ − 1`.
    gains: Vec<f32>,
}

impl GainTable {
    /// The table of `errors[ℓ][f]`, the face errors of the uniform levels
    /// `0..errors.len()` (from [`crate::uniform_level_errors`]), measured
    /// as `gain` for a criterion of `scale`.
    ///
    /// # Panics
    /// When `errors` is empty, longer than the maximum level + 1, or its
    /// entries differ in length.
    #[must_use]
    pub fn from_level_errors(errors: &[Vec<f64>], gain: crate::Gain, scale: f64) -> Self {
        assert!(
            !errors.is_empty() && errors.len() <= usize::from(umesh_core::micro::MAX_LEVEL) + 1,
            "errors at levels 0..=max"
        );
        let faces = errors[0].len();
        assert!(errors.iter().all(|e| e.len() == faces), "one error per face at every level");
        let max_level = (errors.len() - 1) as u8;
        let per_level: Vec<Vec<f32>> = errors
            .windows(2)
            .enumerate()
            .map(|(l, w)| gain.of(&w[0], &w[1], &vec![added(l); faces], scale))
            .collect();
        let mut gains = Vec::with_capacity(faces * usize::from(max_level));
        for f in 0..faces {
            gains.extend(per_level.iter().map(|g| g[f]));
        }
        Self { max_level, gain, gains }
    }

    /// The top level.
    #[must_use]
    pub fn max_level(&self) -> u8 {
        self.max_level
    }

    /// Face f's gain of level ℓ (1..=max) over ℓ − 1.
    ///
    /// # Panics
    /// When `f` or `level` is out of range.
    #[must_use]
    pub fn gain(&self, f: usize, level: u8) -> f32 {
        assert!(
            (1..=self.max_level).contains(&level),
            "level {level} outside 1..={}",
            self.max_level
        );
        self.gains[f * usize::from(self.max_level) + usize::from(level) - 1]
    }

    fn faces(&self) -> usize {
        if self.max_level == 0 { 0 } else { self.gains.len() / usize::from(self.max_level) }
    }

    /// Each face's level before repair. Relative gains (the paper): one
    /// below the first level whose gain is below `threshold`, or the top
    /// level. Gains per micro-triangle: the level that minimizes the face's
    /// error plus `threshold` per micro-triangle — the same as the first
    /// rule where gains fall with the level, and where they do not (a level
    /// that gains little before one that gains much) it looks past the
    /// small one (+0.2 to +0.4 dB at equal size, BENCHMARKS.md). `-∞`:
    /// every face at the top level.
    fn raw_levels(&self, threshold: f32) -> Vec<u8> {
        let m = usize::from(self.max_level);
        if m == 0 {
            return Vec::new();
        }
        if threshold == f32::NEG_INFINITY {
            return vec![self.max_level; self.faces()];
        }
        let t = f64::from(threshold);
        self.gains
            .chunks_exact(m)
            .map(|g| match self.gain {
                crate::Gain::Relative => {
                    g.iter().position(|&x| x < threshold).map_or(self.max_level, |l| l as u8)
                }
                crate::Gain::PerTriangle => {
                    // Σ_{k ≤ ℓ} (τ − g_k) · added_k: the change of
                    // error + τ · triangles from level 0 to ℓ.
                    let (mut best, mut at, mut acc) = (0.0f64, 0u8, 0.0f64);
                    for (k, &x) in g.iter().enumerate() {
                        acc += (t - f64::from(x)) * added(k);
                        if acc < best {
                            (best, at) = (acc, k as u8 + 1);
                        }
                    }
                    at
                }
            })
            .collect()
    }

    /// The values where some face's level can change (unsorted): its gains
    /// (relative), or the slopes between any two of its levels' points
    /// (micro-triangles, error) (per micro-triangle).
    fn cuts(&self) -> Vec<f32> {
        let m = usize::from(self.max_level);
        let mut cuts = Vec::new();
        if m == 0 {
            return cuts;
        }
        match self.gain {
            crate::Gain::Relative => cuts.extend_from_slice(&self.gains),
            crate::Gain::PerTriangle => {
                let (mut e, mut n) = (vec![0.0f64; m + 1], vec![0.0f64; m + 1]);
                for g in self.gains.chunks_exact(m) {
                    for (k, &x) in g.iter().enumerate() {
                        e[k + 1] = e[k] - f64::from(x) * added(k);
                        n[k + 1] = n[k] + added(k);
                    }
                    for a in 0..m {
                        for b in a + 1..=m {
                            cuts.push(((e[a] - e[b]) / (n[b] - n[a])) as f32);
                        }
                    }
                }
            }
        }
        cuts
    }

    /// The assignment of `threshold` on `mesh` (the table's base mesh):
    /// each face at one below the first level whose gain is below it (the
    /// top level if none), raised where a neighbour is two levels above.
    ///
    /// # Panics
    /// When `mesh` does not have the table's face count (a table of level
    /// 0 only gives every face level 0).
    #[must_use]
    pub fn levels(&self, mesh: &TriMesh, threshold: f32) -> Vec<u8> {
        self.levels_on(&EdgeTopology::new(mesh), threshold)
    }

    /// [`GainTable::levels`] on the base mesh's edge topology.
    fn levels_on(&self, edges: &EdgeTopology, threshold: f32) -> Vec<u8> {
        let faces = edges.face_edges.len();
        if self.max_level == 0 {
            return vec![0; faces];
        }
        assert_eq!(self.faces(), faces, "a table of this base mesh");
        let mut levels = self.raw_levels(threshold);
        repair_levels_on(edges, &mut levels);
        levels
    }

    /// The assignment of `threshold` with its micro-face count.
    #[must_use]
    pub fn choose(&self, mesh: &TriMesh, threshold: f32) -> Choice {
        let edges = EdgeTopology::new(mesh);
        let levels = self.levels_on(&edges, threshold);
        let micro_faces = micro_face_count(&edges, &levels);
        Choice { threshold, levels, micro_faces }
    }

    /// The threshold whose assignment has the micro-face count nearest to
    /// `target` (bisection over the table's gains: the count falls as the
    /// threshold rises), if within `tolerance` (relative) of it.
    ///
    /// # Errors
    /// When the nearest count is further than `tolerance · target`.
    pub fn for_budget(
        &self,
        mesh: &TriMesh,
        target: usize,
        tolerance: f64,
    ) -> Result<Choice, BudgetError> {
        let edges = EdgeTopology::new(mesh);
        let thresholds = thresholds(self.cuts());
        let count = |i: usize| {
            let levels = self.levels_on(&edges, thresholds[i]);
            (micro_face_count(&edges, &levels), levels)
        };
        let pick =
            nearest(&thresholds, target, |t| micro_face_count(&edges, &self.levels_on(&edges, t)));
        let (n, levels) = count(pick);
        if n.abs_diff(target) as f64 > tolerance * target as f64 {
            let (below, above) = if n <= target {
                (n, if pick > 0 { count(pick - 1).0 } else { n })
            } else {
                (if pick + 1 < thresholds.len() { count(pick + 1).0 } else { n }, n)
            };
            return Err(BudgetError::Unreachable {
                target,
                tolerance_percent: 100.0 * tolerance,
                max_level: self.max_level,
                below,
                above,
            });
        }
        Ok(Choice { threshold: thresholds[pick], levels, micro_faces: n })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{MicroTopology, zoo};

    fn table_of(faces: usize, max_level: u8, gain: impl Fn(usize, u8) -> f32) -> GainTable {
        kind_of(crate::Gain::Relative, faces, max_level, gain)
    }

    fn kind_of(
        kind: crate::Gain,
        faces: usize,
        max_level: u8,
        gain: impl Fn(usize, u8) -> f32,
    ) -> GainTable {
        let mut gains = Vec::new();
        for f in 0..faces {
            gains.extend((1..=max_level).map(|l| gain(f, l)));
        }
        GainTable { max_level, gain: kind, gains }
    }

    #[test]
    fn per_triangle_gains_look_past_a_small_one() {
        let mesh = zoo::torus(6, 5);
        let nf = mesh.face_count();
        // Level 1 gains little, level 2 much: per micro-triangle the face
        // reaches level 2 at a price both levels together pay for; first-stop
        // (relative) stops it at 0.
        let g = |_, l| if l == 1 { 0.1 } else { 1.0 };
        let per = kind_of(crate::Gain::PerTriangle, nf, 2, g);
        assert!(per.levels(&mesh, 0.5).iter().all(|&l| l == 2));
        assert!(table_of(nf, 2, g).levels(&mesh, 0.5).iter().all(|&l| l == 0));
        // Above the mean gain of both levels, level 0.
        assert!(per.levels(&mesh, 0.9).iter().all(|&l| l == 0));
        // Unseen faces (f32::MIN) stop at level 0 at any finite threshold.
        let unseen = kind_of(crate::Gain::PerTriangle, nf, 2, |_, _| f32::MIN);
        assert!(unseen.levels(&mesh, -1e30).iter().all(|&l| l == 0));
        assert!(unseen.levels(&mesh, f32::NEG_INFINITY).iter().all(|&l| l == 2));
    }

    #[test]
    fn a_face_keeps_the_level_below_its_first_small_gain() {
        let mesh = zoo::torus(6, 5);
        let t = table_of(mesh.face_count(), 3, |f, l| if f == 0 && l == 3 { 0.01 } else { 0.5 });
        let levels = t.levels(&mesh, 0.1);
        assert_eq!(levels[0], 2);
        assert!(levels[1..].iter().all(|&l| l == 3));
        assert!(t.levels(&mesh, 0.6).iter().all(|&l| l == 0));
        assert!(t.levels(&mesh, f32::NEG_INFINITY).iter().all(|&l| l == 3));
    }

    #[test]
    fn counts_match_the_tessellation() {
        let mesh = zoo::torus(6, 5);
        let mut levels: Vec<u8> = (0..mesh.face_count()).map(|f| (f * 7 % 5) as u8).collect();
        umesh_subdiv::repair_levels(&mesh, &mut levels);
        let topo = MicroTopology::new(&mesh, levels.clone()).unwrap();
        assert_eq!(micro_face_count(&EdgeTopology::new(&mesh), &levels), topo.triangles().len());
    }

    #[test]
    fn budgets_land_within_tolerance_or_are_refused() {
        for kind in [crate::Gain::Relative, crate::Gain::PerTriangle] {
            budgets_of(kind);
        }
    }

    fn budgets_of(kind: crate::Gain) {
        let mesh = zoo::torus(8, 6);
        let nf = mesh.face_count();
        // Gains spread so that thresholds sweep levels face by face.
        let t = kind_of(kind, nf, 4, |f, l| ((f * 37 + usize::from(l) * 11) % 97) as f32 / 97.0);
        let edges = EdgeTopology::new(&mesh);
        // Every count any threshold gives, by brute force.
        let mut counts: Vec<usize> = [f32::NEG_INFINITY]
            .into_iter()
            .chain(t.cuts().iter().map(|g| g.next_up()))
            .map(|x| t.choose(&mesh, x).micro_faces)
            .collect();
        counts.sort_unstable();
        for target in [nf * 3, nf * 10, nf * 40, nf * 100, nf * 200] {
            let nearest = counts.iter().map(|&c| c.abs_diff(target)).min().unwrap();
            match t.for_budget(&mesh, target, 0.03) {
                Ok(c) => {
                    assert_eq!(c.micro_faces.abs_diff(target), nearest, "{target}");
                    assert_eq!(c.micro_faces, micro_face_count(&edges, &c.levels));
                    assert!(c.micro_faces.abs_diff(target) * 100 <= target * 3);
                    assert!(MicroTopology::new(&mesh, c.levels.clone()).is_ok());
                    assert_eq!(t.choose(&mesh, c.threshold).micro_faces, c.micro_faces);
                }
                Err(e) => assert!(nearest * 100 > target * 3, "{target}: {e}"),
            }
            // A loose tolerance always finds the nearest.
            let c = t.for_budget(&mesh, target, 1.0).unwrap();
            assert_eq!(c.micro_faces.abs_diff(target), nearest);
        }
        // Above the top level's count, below level 0's: refused, with the
        // nearest counts named.
        let all = nf * 256;
        match t.for_budget(&mesh, all * 2, 0.03) {
            Err(BudgetError::Unreachable { below, .. }) => assert_eq!(below, all),
            other => panic!("{other:?}"),
        }
        assert!(t.for_budget(&mesh, nf / 2, 0.03).is_err());
        // Uniform gains: all or nothing.
        let u = kind_of(kind, nf, 4, |_, _| 0.75);
        assert_eq!(u.for_budget(&mesh, all, 0.03).unwrap().micro_faces, all);
        assert!(u.for_budget(&mesh, all / 3, 0.03).is_err());
    }
}
