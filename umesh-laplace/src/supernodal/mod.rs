//! Supernodal Cholesky `PAPᵀ = LLᵀ` with elimination-tree parallelism, and
//! triangular solves of interleaved multi-column right-hand sides.
//!
//! faer computes the ordering (AMD), the elimination tree and the supernodes
//! once ([`Supernodal::new`] takes its symbolic analysis); the numeric
//! factorization and the solves are ours, in faer's value layout (each
//! supernode an `m × ns` column-major block: the `ns × ns` diagonal block,
//! then one row per entry of the supernode's row pattern). Why: faer's
//! numeric factorization and solves walk the supernodes strictly one after
//! the other, and its parallel variants split dense blocks that are too small
//! to gain on these meshes (BENCHMARKS.md). Supernodes in disjoint subtrees
//! of the elimination tree do not depend on each other, so here:
//!
//! - the tree is cut into *tasks* (unions of whole subtrees, balanced by
//!   their flop estimate) and a *top* (every supernode above a cut, closed
//!   under ancestors), once per pattern, for the thread count at hand;
//! - factorization: tasks run concurrently (left-looking: a supernode gathers
//!   the updates of its descendants, which lie in its own task, and writes
//!   only its own block), then the top runs in order: a wide top supernode
//!   splits its descendants' updates by target column between threads, and
//!   its diagonal block goes through faer's parallel dense Cholesky;
//! - tasks go to threads by greedy list scheduling, heaviest first (by flop
//!   estimate for the factorization, by factor entries for the solves);
//! - forward solve: tasks run concurrently, each writing the rows of the top
//!   into a private buffer that is summed afterwards; then the top;
//! - backward solve: the top, then the tasks concurrently (a supernode reads
//!   only its ancestors' rows and writes its own).
//!
//! Every inner loop runs under `pulp`'s runtime CPU dispatch (AVX2/FMA where
//! the CPU has it) so that it vectorizes on a baseline `x86-64` build.
//!
//! The factorization is in `f64`; the solves are generic over [`Real`], so
//! that a factor rounded to `f32` is solved in `f32` by the same code.
//!
//! The one module of the crate with `unsafe`: tasks share the factor and
//! the solution through [`Shared`], a raw slice (with the lifetime of the
//! borrow it came from, and overflow-checked bounds) whose disjoint blocks
//! they write; each use says why no other task touches that block. Every
//! such argument rests on the schedule's invariants — each supernode is in
//! exactly one task or in the top, a task holds every descendant of its
//! supernodes, the top every ancestor of its own — which
//! [`schedule::schedule`] checks when it builds the schedule, in release
//! builds too.
//!
//! Split by concern, as faer splits its own: this file holds the structure
//! (supernodes, patterns, updates, assembly map) and the task runner;
//! [`schedule`] cuts the elimination tree into tasks and a top; [`factor`]
//! is the numeric factorization; [`solve`] the triangular solves.
#![allow(unsafe_code)]

mod factor;
mod schedule;
mod solve;

pub use solve::SolveScratch;

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use faer::Par;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};
use rayon::prelude::*;

use crate::Error;
use factor::FactorWs;
use schedule::Schedule;

const NONE: u32 = u32::MAX;
/// Diagonal blocks with more columns than this use faer's blocked Cholesky
/// and triangular solve; smaller ones the fused panel loop below.
const DENSE_PANEL: usize = 32;
/// Update products with more multiply-adds than this go through faer's
/// matrix product into a buffer; smaller ones through the 4-column loop.
const DENSE_UPDATE: usize = 1 << 15;
/// Rows per parallel chunk of the solve's permutations.
const PERMUTE_CHUNK: usize = 16_384;
/// Columns per product buffer of a large update.
const DENSE_BLOCK: usize = 128;
/// Tasks per thread: enough slack for work stealing to even out the
/// estimates.
const TASKS_PER_THREAD: usize = 4;
/// The cut stops before the top would hold more than this share of the
/// estimated work (a deep, narrow tree keeps most of it in the tasks).
const TOP_CAP: f64 = 0.9;
/// Top supernodes at least this wide split their updates between threads.
const PARALLEL_COLUMNS: usize = 64;

/// One descendant's contribution to a supernode: rows `p0 .. p0 + pmid` of
/// `d`'s pattern are columns of the target supernode.
#[derive(Clone, Copy, Debug)]
struct Update {
    d: u32,
    p0: u32,
    pmid: u32,
}

/// The symbolic structure, the assembly map and the parallel schedule of one
/// matrix pattern.
pub(crate) struct Supernodal {
    n: usize,
    /// Scheduled for more than one thread (else everything runs on the
    /// calling thread).
    parallel: bool,
    /// `perm[new] = old`, `perm_inv[old] = new`.
    perm: Vec<u32>,
    perm_inv: Vec<u32>,
    /// First column of each supernode, and `n` (length supernodes + 1).
    begin: Vec<usize>,
    /// Row pattern (below the diagonal block) of supernode `s`:
    /// `rows[pat_ptr[s] .. pat_ptr[s + 1]]`, ascending.
    pat_ptr: Vec<usize>,
    rows: Vec<u32>,
    /// Start of each supernode's block in the value array (length + 1).
    val_ptr: Vec<usize>,
    /// Updates into supernode `s`: `upd[upd_ptr[s] .. upd_ptr[s + 1]]`.
    upd_ptr: Vec<usize>,
    upd: Vec<Update>,
    /// Entries of `A` per supernode: (offset in the block, index in the
    /// value array of `A`).
    asm_ptr: Vec<usize>,
    asm: Vec<[u32; 2]>,
    /// Supernodes of each task, ascending (descendants first).
    tasks: Vec<Vec<u32>>,
    /// Tasks by decreasing estimated factorization work, and by decreasing
    /// factor entries (the solve's work).
    factor_order: Vec<u32>,
    solve_order: Vec<u32>,
    /// Supernodes above every task, ascending.
    top: Vec<u32>,
    /// Columns of the top supernodes, in slot order.
    top_cols: Vec<u32>,
    /// Per pattern entry, where the forward solve writes: the row itself
    /// (`< n`) or `n +` its slot in the task's private top buffer.
    fwd_dest: Vec<u32>,
    /// Longest row pattern.
    max_pattern: usize,
    max_cols: usize,
    /// Largest update product buffer (at most `DENSE_BLOCK` columns).
    max_product: usize,
    pool: Mutex<Vec<FactorWs>>,
    /// The permuted right-hand side and the tasks' private top rows.
    solve_buffers: Mutex<SolveScratch>,
}

/// A slice shared between tasks that write disjoint parts of it, for no
/// longer than the exclusive borrow `'a` it was made from.
#[derive(Clone, Copy)]
struct Shared<'a, T = f64> {
    ptr: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: `Shared` is only handed to tasks that access disjoint ranges, or
// ranges that are finished before the task starts (see the module docs);
// the data outlives it (`'a`), and `T` is plain data (`Send + Sync`).
unsafe impl<T: Send + Sync> Send for Shared<'_, T> {}
unsafe impl<T: Send + Sync> Sync for Shared<'_, T> {}

impl<'a, T> Shared<'a, T> {
    fn new(s: &'a mut [T]) -> Self {
        Self { ptr: s.as_mut_ptr(), len: s.len(), _borrow: std::marker::PhantomData }
    }

    /// `start .. start + len`, checked against overflow and the length.
    fn checked(&self, start: usize, len: usize) -> usize {
        let end = start.checked_add(len);
        assert!(end.is_some_and(|e| e <= self.len), "{start} + {len} is outside {}", self.len);
        start
    }

    /// # Safety
    /// No other task accesses `start .. start + len` while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice_mut(&self, start: usize, len: usize) -> &'a mut [T] {
        let start = self.checked(start, len);
        // SAFETY: in bounds (checked) of a borrow that lives for `'a`;
        // exclusivity is the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) }
    }

    /// # Safety
    /// No task writes `start .. start + len` while the slice lives.
    unsafe fn slice(&self, start: usize, len: usize) -> &'a [T] {
        let start = self.checked(start, len);
        // SAFETY: in bounds (checked) of a borrow that lives for `'a`; no
        // concurrent writer by contract.
        unsafe { std::slice::from_raw_parts(self.ptr.add(start), len) }
    }
}

/// The element type of a factor and of its solves: `f64`, or `f32` for a
/// factor kept in single precision, which halves what a solve reads
/// (`crate::Precision`).
pub(crate) trait Real:
    faer::traits::ComplexField
    + Copy
    + Send
    + Sync
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::iter::Sum
{
    const ZERO: Self;
    const ONE: Self;
    /// `self · a + b`, fused.
    fn fma(self, a: Self, b: Self) -> Self;
    /// Rounds to the nearest value of this type.
    fn from_f64(x: f64) -> Self;
    /// Widens to `f64` (exactly).
    fn to_f64(self) -> f64;
    /// The permuted right-hand side and the private top rows of `scratch`
    /// in this type.
    fn buffers(scratch: &mut SolveScratch) -> (&mut Vec<Self>, &mut Vec<Self>);
}

/// [`Real`] for a float type whose solve buffers are `$xp` and
/// `$private` of [`SolveScratch`].
macro_rules! real {
    ($t:ty, $xp:ident, $private:ident) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline(always)]
            fn fma(self, a: Self, b: Self) -> Self {
                self.mul_add(a, b)
            }
            #[inline(always)]
            #[allow(clippy::cast_possible_truncation, clippy::unnecessary_cast)]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            fn buffers(scratch: &mut SolveScratch) -> (&mut Vec<Self>, &mut Vec<Self>) {
                (&mut scratch.$xp, &mut scratch.$private)
            }
        }
    };
}

real!(f64, xp, private);
real!(f32, xp32, private32);

fn to_u32(v: usize, what: &str) -> Result<u32, Error> {
    u32::try_from(v)
        .ok()
        .filter(|&v| v != NONE)
        .ok_or_else(|| Error::Factorization(format!("{what} ({v}) exceeds the 32-bit index range")))
}

impl Supernodal {
    /// The structure of faer's supernodal analysis `symbolic` of a matrix with
    /// full symmetric column pattern (`col_ptr`, `row_idx`), scheduled for
    /// `threads` threads.
    pub(crate) fn new(
        symbolic: &SymbolicCholesky<usize>,
        col_ptr: &[usize],
        row_idx: &[usize],
        threads: usize,
    ) -> Result<Self, Error> {
        let sn = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sn) => Some(sn),
            // faer analyses an empty matrix as simplicial, whatever asked.
            SymbolicCholeskyRaw::Simplicial(_) if symbolic.nrows() == 0 => None,
            SymbolicCholeskyRaw::Simplicial(_) => {
                return Err(Error::Factorization("expected a supernodal analysis".into()));
            }
        };
        let n = symbolic.nrows();
        let nsn = sn.map_or(0, |sn| sn.n_supernodes());
        to_u32(n, "matrix order")?;
        to_u32(row_idx.len(), "stored entries")?;
        let (perm, perm_inv): (Vec<usize>, Vec<usize>) = match symbolic.perm() {
            Some(p) => (p.arrays().0.to_vec(), p.arrays().1.to_vec()),
            None => ((0..n).collect(), (0..n).collect()),
        };
        let mut begin = sn.map_or(Vec::new(), |sn| sn.supernode_begin().to_vec());
        begin.push(n);
        let mut pat_ptr = Vec::with_capacity(nsn + 1);
        let mut rows = Vec::new();
        let mut val_ptr = Vec::with_capacity(nsn + 1);
        pat_ptr.push(0);
        val_ptr.push(0);
        let mut sn_of_col = vec![0u32; n];
        for s in 0..nsn {
            sn_of_col[begin[s]..begin[s + 1]].fill(s as u32);
            let pattern = sn.map_or(&[][..], |sn| sn.supernode(s).pattern());
            rows.extend(pattern.iter().map(|&r| r as u32));
            pat_ptr.push(rows.len());
            let ns = begin[s + 1] - begin[s];
            val_ptr.push(val_ptr[s] + ns * (ns + pattern.len()));
        }
        debug_assert_eq!(val_ptr[nsn], sn.map_or(0, |sn| sn.len_val()));

        // Updates: runs of each descendant's pattern that fall into one
        // supernode, grouped by that supernode (counting sort, stable in d).
        let mut runs = Vec::new();
        let mut parent = vec![NONE; nsn];
        for d in 0..nsn {
            let pat = &rows[pat_ptr[d]..pat_ptr[d + 1]];
            if let Some(&r) = pat.first() {
                parent[d] = sn_of_col[r as usize];
            }
            let mut p = 0;
            while p < pat.len() {
                let s = sn_of_col[pat[p] as usize];
                let q = p + pat[p..].iter().take_while(|&&r| sn_of_col[r as usize] == s).count();
                runs.push((s, Update { d: d as u32, p0: p as u32, pmid: (q - p) as u32 }));
                p = q;
            }
        }
        let mut upd_ptr = vec![0usize; nsn + 1];
        for &(s, _) in &runs {
            upd_ptr[s as usize + 1] += 1;
        }
        for s in 0..nsn {
            upd_ptr[s + 1] += upd_ptr[s];
        }
        let mut fill = upd_ptr.clone();
        let mut upd = vec![Update { d: 0, p0: 0, pmid: 0 }; runs.len()];
        for &(s, u) in &runs {
            upd[fill[s as usize]] = u;
            fill[s as usize] += 1;
        }
        drop(runs);

        // Assembly: each lower entry (permuted) of A into its block.
        let mut asm_ptr = vec![0usize; nsn + 1];
        let inv = &perm_inv;
        let lower = |jo: usize| {
            let j = inv[jo];
            (col_ptr[jo]..col_ptr[jo + 1])
                .map(move |p| (inv[row_idx[p]], j, p))
                .filter(|&(i, j, _)| i >= j)
        };
        for jo in 0..n {
            for (_, j, _) in lower(jo) {
                asm_ptr[sn_of_col[j] as usize + 1] += 1;
            }
        }
        for s in 0..nsn {
            asm_ptr[s + 1] += asm_ptr[s];
        }
        let mut fill = asm_ptr.clone();
        let mut asm = vec![[0u32; 2]; asm_ptr[nsn]];
        for jo in 0..n {
            for (i, j, p) in lower(jo) {
                let s = sn_of_col[j] as usize;
                let (c0, c1) = (begin[s], begin[s + 1]);
                let pat = &rows[pat_ptr[s]..pat_ptr[s + 1]];
                let local = if i < c1 {
                    i - c0
                } else {
                    match pat.binary_search(&(i as u32)) {
                        Ok(k) => c1 - c0 + k,
                        Err(_) => {
                            return Err(Error::Factorization(format!(
                                "entry ({i}, {j}) outside the symbolic pattern"
                            )));
                        }
                    }
                };
                let offset = (j - c0) * (c1 - c0 + pat.len()) + local;
                asm[fill[s]] = [to_u32(offset, "supernode block size")?, p as u32];
                fill[s] += 1;
            }
        }

        // Flop estimates, per supernode and per subtree.
        let ncols = |s: usize| begin[s + 1] - begin[s];
        let npat = |s: usize| pat_ptr[s + 1] - pat_ptr[s];
        let mut own = vec![0f64; nsn];
        let mut max_product = 0;
        for s in 0..nsn {
            let ns = ncols(s) as f64;
            own[s] =
                ns * ns * (ns / 3.0 + npat(s) as f64 / 2.0) + (asm_ptr[s + 1] - asm_ptr[s]) as f64;
            for u in &upd[upd_ptr[s]..upd_ptr[s + 1]] {
                let d = u.d as usize;
                let q = npat(d) - u.p0 as usize;
                let work = q * u.pmid as usize * ncols(d);
                own[s] += ((q - u.pmid as usize / 2) * u.pmid as usize * ncols(d)) as f64;
                if work > DENSE_UPDATE {
                    max_product = max_product.max(q * DENSE_BLOCK.min(u.pmid as usize));
                }
            }
        }
        let Schedule { tasks, factor_order, solve_order, top, top_cols, top_slot, owner } =
            schedule::schedule(&parent, &own, &begin, &val_ptr, n, threads)?;
        let mut fwd_dest = rows.clone();
        for s in 0..nsn {
            if owner[s] == NONE {
                continue;
            }
            for p in pat_ptr[s]..pat_ptr[s + 1] {
                let r = rows[p] as usize;
                if owner[sn_of_col[r] as usize] != owner[s] {
                    debug_assert_ne!(
                        top_slot[r], NONE,
                        "an ancestor outside the task is in the top"
                    );
                    fwd_dest[p] = to_u32(n + top_slot[r] as usize, "matrix order")?;
                }
            }
        }

        let max_pattern = (0..nsn).map(npat).max().unwrap_or(0);
        let max_cols = (0..nsn).map(ncols).max().unwrap_or(0);
        Ok(Self {
            n,
            parallel: threads > 1,
            perm: perm.iter().map(|&p| p as u32).collect(),
            perm_inv: perm_inv.iter().map(|&p| p as u32).collect(),
            begin,
            pat_ptr,
            rows,
            val_ptr,
            upd_ptr,
            upd,
            asm_ptr,
            asm,
            tasks,
            factor_order,
            solve_order,
            top,
            top_cols,
            fwd_dest,
            max_pattern,
            max_cols,
            max_product,
            pool: Mutex::new(Vec::new()),
            solve_buffers: Mutex::new(SolveScratch::default()),
        })
    }

    /// Runs `f` on every task: in `order` on the calling thread, or, when
    /// parallel, on rayon's threads, each free thread taking the next task
    /// of `order` (heaviest first: greedy list scheduling). Stops at, and
    /// returns, an error.
    fn run_tasks(
        &self,
        order: &[u32],
        f: impl Fn(usize) -> Result<(), usize> + Sync,
    ) -> Result<(), usize> {
        if !self.parallel || order.len() <= 1 {
            return order.iter().try_for_each(|&t| f(t as usize));
        }
        let next = AtomicUsize::new(0);
        let workers = rayon::current_num_threads().min(order.len());
        (0..workers).into_par_iter().with_max_len(1).try_for_each(|_| {
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&t) = order.get(i) else { return Ok(()) };
                if let Err(e) = f(t as usize) {
                    next.store(order.len(), Ordering::Relaxed);
                    return Err(e);
                }
            }
        })
    }

    /// Dense kernels of the top: parallel unless scheduled for one thread.
    fn top_par(&self) -> Par {
        if self.parallel { Par::rayon(0) } else { Par::Seq }
    }

    /// Length of the factor's value array.
    pub(crate) fn len_val(&self) -> usize {
        *self.val_ptr.last().unwrap_or(&0)
    }

    /// Concurrent tasks and top supernodes of the schedule.
    #[cfg(test)]
    pub(crate) fn schedule(&self) -> (usize, usize) {
        (self.tasks.len(), self.top.len())
    }

    /// Columns, pattern and values of supernode `s` in the factor `l`.
    #[inline(always)]
    fn block<'l, T>(&self, s: usize, l: &'l [T]) -> (usize, usize, &[u32], &'l [T]) {
        let (c0, ns, pat, start) = self.supernode(s);
        (c0, ns, pat, &l[start..start + (ns + pat.len()) * ns])
    }

    /// Columns, pattern and block start of supernode `s`.
    #[inline(always)]
    fn supernode(&self, s: usize) -> (usize, usize, &[u32], usize) {
        let (c0, c1) = (self.begin[s], self.begin[s + 1]);
        let pat = &self.rows[self.pat_ptr[s]..self.pat_ptr[s + 1]];
        (c0, c1 - c0, pat, self.val_ptr[s])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laplacian::{Pattern, Weights, edge_weights};
    use faer::Side;
    use faer::sparse::linalg::SupernodalThreshold;
    use faer::sparse::linalg::cholesky::{
        CholeskySymbolicParams, SymmetricOrdering, factorize_symbolic_cholesky,
    };
    use umesh_core::{TriMesh, sample, zoo};

    fn system(mesh: &TriMesh) -> (Pattern, Vec<f64>, SymbolicCholesky<usize>) {
        let p = Pattern::new(mesh);
        let mut w = vec![0.0; p.edges.len()];
        edge_weights(&p, &mesh.positions, Weights::Cotangent, &mut w);
        let mut v = vec![0.0; p.nnz()];
        p.fill(&w, 1.0, 10.0, &mut v);
        let sym = factorize_symbolic_cholesky(
            p.symbolic().as_ref(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .unwrap();
        (p, v, sym)
    }

    /// A schedule for four threads, run on four threads, factors and solves
    /// exactly as the one-thread schedule: every zoo mesh (a disconnected
    /// one included) and a sphere large enough to have tasks and a top.
    #[test]
    fn a_wide_schedule_factors_and_solves_like_one_thread() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        let mut meshes = zoo::all();
        meshes.push(("icosphere", sample::icosphere(30)));
        for (name, mesh) in meshes {
            let (p, v, sym) = system(&mesh);
            let one = Supernodal::new(&sym, &p.col_ptr, &p.row_idx, 1).unwrap();
            let wide = Supernodal::new(&sym, &p.col_ptr, &p.row_idx, 4).unwrap();
            assert_eq!(one.schedule(), (1, 0), "{name}");
            if name == "icosphere" {
                let (tasks, top) = wide.schedule();
                assert!(tasks > 4 && top > 0, "{name}: {tasks} tasks, {top} top supernodes");
            }
            let (mut l1, mut l4) = (vec![0.0; one.len_val()], vec![0.0; wide.len_val()]);
            one.factorize(&v, &mut l1).unwrap();
            pool.install(|| wide.factorize(&v, &mut l4)).unwrap();
            let diff = l1.iter().zip(&l4).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-12, "{name}: factors differ by {diff}");
            for k in 1..=5 {
                let b: Vec<f64> = (0..k * p.n).map(|i| (0.7 * i as f64).sin()).collect();
                let (mut x1, mut x4) = (b.clone(), b.clone());
                one.solve(&l1, &mut x1, k, None);
                pool.install(|| wide.solve(&l4, &mut x4, k, Some(&mut SolveScratch::default())));
                let diff = x1.iter().zip(&x4).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(diff < 1e-12, "{name}, k = {k}: solves differ by {diff}");
            }
        }
    }

    /// A non-positive pivot anywhere (in a task or in the top) is reported
    /// with its original column, on either schedule.
    #[test]
    fn a_negative_pivot_is_found_in_tasks_and_top() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        let mesh = sample::icosphere(30);
        let (p, v, sym) = system(&mesh);
        let wide = Supernodal::new(&sym, &p.col_ptr, &p.row_idx, 4).unwrap();
        let perm = sym.perm().unwrap().arrays().0.to_vec();
        // The last column is in the top; the first in a task.
        for new in [0, p.n - 1] {
            let old = perm[new];
            let mut bad = v.clone();
            bad[p.diag[old]] = -1.0;
            let mut l = vec![0.0; wide.len_val()];
            assert_eq!(pool.install(|| wide.factorize(&bad, &mut l)), Err(old));
        }
    }
}
