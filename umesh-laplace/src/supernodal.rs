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
//! The one module of the crate with `unsafe`: tasks share the factor and
//! the solution through [`Shared`], a raw slice whose disjoint blocks they
//! write; each use says why no other task touches that block.
#![allow(unsafe_code)]

use std::collections::BinaryHeap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{
    LltError, LltRegularization, cholesky_in_place, cholesky_in_place_scratch,
};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::Error;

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

/// Per-thread factorization scratch.
struct FactorWs {
    /// Global row → row of the current supernode's block (or [`NONE`]).
    map: Vec<u32>,
    /// Target rows of one update.
    target: Vec<usize>,
    /// Update products.
    tmp: Vec<f64>,
    stack: MemBuffer,
}

/// Buffers of a solve, owned by the caller and reused across solves
/// (see [`crate::Reparam::from_differential_with`]).
#[derive(Clone, Debug, Default)]
pub struct SolveScratch {
    /// The permuted right-hand side.
    xp: Vec<f64>,
    /// Per-task private rows of the top.
    private: Vec<f64>,
    /// Column groups of solves with more than four columns.
    group: Vec<f64>,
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

/// A slice shared between tasks that write disjoint parts of it.
#[derive(Clone, Copy)]
struct Shared {
    ptr: *mut f64,
    len: usize,
}

// SAFETY: `Shared` is only handed to tasks that access disjoint ranges, or
// ranges that are finished before the task starts (see the module docs).
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    fn new(s: &mut [f64]) -> Self {
        Self { ptr: s.as_mut_ptr(), len: s.len() }
    }

    /// # Safety
    /// No other task accesses `start .. start + len` while the slice lives.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice_mut<'a>(&self, start: usize, len: usize) -> &'a mut [f64] {
        assert!(start + len <= self.len);
        // SAFETY: in bounds (checked); exclusivity is the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) }
    }

    /// # Safety
    /// No task writes `start .. start + len` while the slice lives.
    unsafe fn slice<'a>(&self, start: usize, len: usize) -> &'a [f64] {
        assert!(start + len <= self.len);
        // SAFETY: in bounds (checked); no concurrent writer by contract.
        unsafe { std::slice::from_raw_parts(self.ptr.add(start), len) }
    }
}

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
        let mut subtree = own.clone();
        let mut children = vec![Vec::new(); nsn];
        let mut roots = Vec::new();
        for s in 0..nsn {
            match parent[s] {
                NONE => roots.push(s as u32),
                p => {
                    if p as usize <= s {
                        return Err(Error::Factorization(format!(
                            "supernode {s} has parent {p} below it"
                        )));
                    }
                    subtree[p as usize] += subtree[s];
                    children[p as usize].push(s as u32);
                }
            }
        }

        // Cut the tree: split the largest subtree until every one is small
        // enough for `TASKS_PER_THREAD` tasks per thread, or the top would
        // hold more than a tenth of the work.
        let total: f64 = own.iter().sum();
        let mut top = Vec::new();
        let mut task_roots = Vec::new();
        let key = |s: u32| (subtree[s as usize] as u64, s);
        if threads <= 1 {
            task_roots = roots;
        } else {
            let limit = total / (threads * TASKS_PER_THREAD) as f64;
            let mut heap: BinaryHeap<(u64, u32)> = roots.iter().map(|&s| key(s)).collect();
            let mut top_work = 0.0;
            while let Some(&(_, s)) = heap.peek() {
                let s_work = subtree[s as usize];
                if s_work <= limit || top_work + own[s as usize] > TOP_CAP * total {
                    break;
                }
                heap.pop();
                top.push(s);
                top_work += own[s as usize];
                heap.extend(children[s as usize].iter().map(|&c| key(c)));
            }
            task_roots.extend(heap.into_iter().map(|(_, s)| s));
        }
        top.sort_unstable();
        // Longest processing time first: the heaviest subtree goes to the
        // least-loaded task.
        task_roots.sort_unstable_by(|a, b| subtree[*b as usize].total_cmp(&subtree[*a as usize]));
        let ntasks = if threads <= 1 { 1 } else { threads * TASKS_PER_THREAD };
        let ntasks = ntasks.min(task_roots.len()).max(1);
        let mut tasks = vec![Vec::new(); ntasks];
        let mut load: BinaryHeap<std::cmp::Reverse<(u64, usize)>> =
            (0..ntasks).map(|t| std::cmp::Reverse((0, t))).collect();
        let mut owner = vec![NONE; nsn];
        let mut stack = Vec::new();
        for &r in &task_roots {
            // The heap holds `ntasks ≥ 1` entries: one is popped and pushed back.
            let Some(std::cmp::Reverse((l, t))) = load.pop() else { break };
            load.push(std::cmp::Reverse((l + subtree[r as usize] as u64, t)));
            stack.push(r);
            while let Some(s) = stack.pop() {
                tasks[t].push(s);
                owner[s as usize] = t as u32;
                stack.extend(&children[s as usize]);
            }
        }
        for t in &mut tasks {
            t.sort_unstable();
        }
        tasks.retain(|t| !t.is_empty());
        let by = |work: &dyn Fn(usize) -> f64| {
            let mut order: Vec<u32> = (0..tasks.len() as u32).collect();
            let w: Vec<f64> =
                tasks.iter().map(|t| t.iter().map(|&s| work(s as usize)).sum()).collect();
            order.sort_by(|&a, &b| w[b as usize].total_cmp(&w[a as usize]));
            order
        };
        let factor_order = by(&|s| own[s]);
        let solve_order = by(&|s| (val_ptr[s + 1] - val_ptr[s]) as f64);
        let mut top_slot = vec![NONE; n];
        let mut top_cols = Vec::new();
        for &s in &top {
            for c in begin[s as usize]..begin[s as usize + 1] {
                top_slot[c] = top_cols.len() as u32;
                top_cols.push(c as u32);
            }
        }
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

    fn take_ws(&self) -> FactorWs {
        let cached = self.pool.lock().map(|mut p| p.pop()).unwrap_or(None);
        cached.unwrap_or_else(|| FactorWs {
            map: vec![NONE; self.n],
            target: Vec::with_capacity(self.max_pattern),
            tmp: vec![0.0; (4 * self.max_pattern).max(self.max_product)],
            stack: MemBuffer::new(cholesky_in_place_scratch::<f64>(
                self.max_cols,
                Par::rayon(0),
                Default::default(),
            )),
        })
    }

    fn give_ws(&self, ws: FactorWs) {
        if let Ok(mut p) = self.pool.lock() {
            p.push(ws);
        }
    }

    /// Factorizes the matrix whose full-pattern values are `values` into
    /// `l` (length [`Supernodal::len_val`]).
    ///
    /// # Errors
    /// The first non-positive pivot found, as a column of the *original*
    /// numbering.
    pub(crate) fn factorize(&self, values: &[f64], l: &mut [f64]) -> Result<(), usize> {
        assert_eq!(l.len(), self.len_val());
        let shared = Shared::new(l);
        let run = |sns: &[u32], par: Par| {
            let mut ws = self.take_ws();
            let result = pulp::Arch::new().dispatch(FactorRun {
                this: self,
                sns,
                values,
                l: shared,
                ws: &mut ws,
                par,
            });
            self.give_ws(ws);
            result
        };
        self.run_tasks(&self.factor_order, |t| run(&self.tasks[t], Par::Seq))
            .and_then(|()| run(&self.top, self.top_par()))
            .map_err(|c| self.perm[c] as usize)
    }

    /// `x ← (PᵀLLᵀP)⁻¹ x` for row-major `n × k` data, with the factor `l`,
    /// in `scratch`'s buffers, or in buffers kept inside the solver between
    /// solves when `scratch` is `None` (a fresh 2 MB vector costs its page
    /// faults every time; a solve that finds them in use by another thread
    /// allocates its own).
    pub(crate) fn solve(
        &self,
        l: &[f64],
        x: &mut [f64],
        k: usize,
        scratch: Option<&mut SolveScratch>,
    ) {
        let n = self.n;
        assert_eq!(x.len(), n * k);
        let mut cached = self.solve_buffers.try_lock();
        let mut own = SolveScratch::default();
        let scratch = match (scratch, cached.as_deref_mut()) {
            (Some(s), _) => s,
            (None, Ok(s)) => s,
            (None, Err(_)) => &mut own,
        };
        self.solve_in(l, x, k, scratch);
    }

    fn solve_in(&self, l: &[f64], x: &mut [f64], k: usize, scratch: &mut SolveScratch) {
        let n = self.n;
        match k {
            0 => {}
            1 => self.solve_k::<1>(l, x, scratch),
            2 => self.solve_k::<2>(l, x, scratch),
            3 => self.solve_k::<3>(l, x, scratch),
            4 => self.solve_k::<4>(l, x, scratch),
            _ => {
                let mut group = std::mem::take(&mut scratch.group);
                group.resize(4 * n, 0.0);
                for c0 in (0..k).step_by(4) {
                    let w = (k - c0).min(4);
                    let g = &mut group[..w * n];
                    for (i, row) in g.chunks_exact_mut(w).enumerate() {
                        row.copy_from_slice(&x[i * k + c0..i * k + c0 + w]);
                    }
                    self.solve_in(l, g, w, scratch);
                    for (i, row) in g.chunks_exact(w).enumerate() {
                        x[i * k + c0..i * k + c0 + w].copy_from_slice(row);
                    }
                }
                scratch.group = group;
            }
        }
    }

    fn solve_k<const K: usize>(&self, l: &[f64], x: &mut [f64], scratch: &mut SolveScratch) {
        let SolveScratch { xp, private, .. } = scratch;
        let n = self.n;
        xp.resize(n * K, 0.0);
        self.permute::<K>(xp, x, &self.perm);
        let slots = self.top_cols.len() * K;
        let stride = slots.max(1);
        private.clear();
        private.resize(stride * self.tasks.len(), 0.0);
        let xs = Shared::new(xp);
        let solve_run = |sns: &[u32], private: &mut [f64], forward: bool| {
            pulp::Arch::new().dispatch(SolveRun::<K> {
                this: self,
                l,
                x: xs,
                private,
                sns,
                forward,
                par: Par::Seq,
            });
        };
        // Forward: tasks (own rows direct, top rows private), then the top.
        let buffers: Vec<Mutex<&mut [f64]>> = private.chunks_mut(stride).map(Mutex::new).collect();
        let _ = self.run_tasks(&self.solve_order, |t| {
            let mut p = buffers[t].lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            solve_run(&self.tasks[t], &mut p, true);
            Ok(())
        });
        drop(buffers);
        if slots > 0 {
            for p in private.chunks_exact(stride) {
                for (slot, &c) in self.top_cols.iter().enumerate() {
                    for k in 0..K {
                        xp[c as usize * K + k] += p[slot * K + k];
                    }
                }
            }
        }
        let xs = Shared::new(xp);
        let solve_run = |sns: &[u32], forward: bool, par: Par| {
            pulp::Arch::new().dispatch(SolveRun::<K> {
                this: self,
                l,
                x: xs,
                private: &mut [],
                sns,
                forward,
                par,
            });
        };
        let top_par = self.top_par();
        solve_run(&self.top, true, top_par);
        // Backward: the top, then the tasks.
        solve_run(&self.top, false, top_par);
        let _ = self.run_tasks(&self.solve_order, |t| {
            solve_run(&self.tasks[t], false, Par::Seq);
            Ok(())
        });
        self.permute::<K>(x, xp, &self.perm_inv);
    }

    /// `dst[i] = src[map[i]]` for rows of `K` values, on rayon's threads
    /// when the schedule is parallel.
    fn permute<const K: usize>(&self, dst: &mut [f64], src: &[f64], map: &[u32]) {
        let rows = |(c, chunk): (usize, &mut [f64])| {
            for (i, d) in chunk.chunks_exact_mut(K).enumerate() {
                let r = map[c * PERMUTE_CHUNK + i] as usize;
                d.copy_from_slice(&src[r * K..r * K + K]);
            }
        };
        if self.parallel {
            dst.par_chunks_mut(PERMUTE_CHUNK * K).enumerate().for_each(rows);
        } else {
            dst.chunks_mut(PERMUTE_CHUNK * K).enumerate().for_each(rows);
        }
    }

    /// Columns, pattern and values of supernode `s` in the factor `l`.
    #[inline(always)]
    fn block<'l>(&self, s: usize, l: &'l [f64]) -> (usize, usize, &[u32], &'l [f64]) {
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

/// Factorization of a list of supernodes, in order, under CPU dispatch.
struct FactorRun<'a> {
    this: &'a Supernodal,
    sns: &'a [u32],
    values: &'a [f64],
    l: Shared,
    ws: &'a mut FactorWs,
    par: Par,
}

impl pulp::WithSimd for FactorRun<'_> {
    type Output = Result<(), usize>;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Self::Output {
        for &s in self.sns {
            factor_supernode(self.this, s as usize, self.values, self.l, self.ws, self.par)?;
        }
        Ok(())
    }
}

/// Left-looking factorization of supernode `s`: assemble its columns of `A`,
/// subtract every descendant's update, factor the panel. Returns the
/// (permuted) column of a non-positive pivot.
///
/// With a parallel `par` (the top of the tree) and a wide supernode, the
/// updates are split by target column into one range per thread, each range
/// applying every update to its own columns.
#[inline(always)]
fn factor_supernode(
    sym: &Supernodal,
    s: usize,
    values: &[f64],
    l: Shared,
    ws: &mut FactorWs,
    par: Par,
) -> Result<(), usize> {
    let (c0, ns, pat, start) = sym.supernode(s);
    let m = ns + pat.len();
    // SAFETY: block s is written only here, by the one task that owns s.
    let ls = unsafe { l.slice_mut(start, m * ns) };
    ls.fill(0.0);
    for &[offset, src] in &sym.asm[sym.asm_ptr[s]..sym.asm_ptr[s + 1]] {
        ls[offset as usize] += values[src as usize];
    }
    for (i, &r) in pat.iter().enumerate() {
        ws.map[r as usize] = (ns + i) as u32;
    }
    let updates = &sym.upd[sym.upd_ptr[s]..sym.upd_ptr[s + 1]];
    let threads = par.degree();
    if threads > 1 && ns >= PARALLEL_COLUMNS {
        // Column ranges of equal lower-trapezoid area: column j has m − j rows.
        let area = |j: usize| (j * m) as f64 - (j * j) as f64 / 2.0;
        let parts = threads * 2;
        let mut cuts = vec![0usize];
        for p in 1..parts {
            let goal = area(ns) * p as f64 / parts as f64;
            let j = (0..ns).find(|&j| area(j) >= goal).unwrap_or(ns);
            cuts.push(j.max(*cuts.last().unwrap_or(&0)));
        }
        cuts.push(ns);
        let mut chunks = Vec::with_capacity(parts);
        let mut rest = &mut ls[..];
        for w in cuts.windows(2) {
            let (head, tail) = rest.split_at_mut((w[1] - w[0]) * m);
            chunks.push((w[0]..w[1], head));
            rest = tail;
        }
        let map = &ws.map[..];
        chunks.into_par_iter().with_max_len(1).for_each(|(cols, chunk)| {
            let mut part = sym.take_ws();
            pulp::Arch::new().dispatch(UpdateRun {
                sym,
                updates,
                c0,
                m,
                cols,
                ls: chunk,
                map,
                target: &mut part.target,
                tmp: &mut part.tmp,
                l,
            });
            sym.give_ws(part);
        });
    } else {
        let FactorWs { map, target, tmp, .. } = ws;
        apply_updates(sym, updates, c0, m, 0..ns, ls, map, target, tmp, l);
    }
    for &r in pat {
        ws.map[r as usize] = NONE;
    }
    factor_panel(ls, m, ns, par, &mut ws.stack).map_err(|j| c0 + j)
}

/// [`apply_updates`] on one thread of a column-split supernode, under CPU
/// dispatch.
struct UpdateRun<'a> {
    sym: &'a Supernodal,
    updates: &'a [Update],
    c0: usize,
    m: usize,
    cols: std::ops::Range<usize>,
    ls: &'a mut [f64],
    map: &'a [u32],
    target: &'a mut Vec<usize>,
    tmp: &'a mut [f64],
    l: Shared,
}

impl pulp::WithSimd for UpdateRun<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Self { sym, updates, c0, m, cols, ls, map, target, tmp, l } = self;
        apply_updates(sym, updates, c0, m, cols, ls, map, target, tmp, l);
    }
}

/// Subtracts `updates` from the columns `cols` of a supernode block (`ls`
/// holds just those columns, `m` rows each; the supernode starts at column
/// `c0`; `map` sends its pattern rows to block rows).
#[inline(always)]
fn apply_updates(
    sym: &Supernodal,
    updates: &[Update],
    c0: usize,
    m: usize,
    cols: std::ops::Range<usize>,
    ls: &mut [f64],
    map: &[u32],
    target: &mut Vec<usize>,
    tmp: &mut [f64],
    l: Shared,
) {
    for u in updates {
        let (_, nd, dpat, dstart) = sym.supernode(u.d as usize);
        let md = nd + dpat.len();
        let (p0, pmid) = (u.p0 as usize, u.pmid as usize);
        let sub = &dpat[p0..];
        let q = sub.len();
        // Target columns are ascending: keep those in `cols`.
        let first = |c: usize| sub[..pmid].partition_point(|&r| (r as usize) < c0 + c);
        let (jlo, jhi) = (first(cols.start), first(cols.end));
        if jlo == jhi {
            continue;
        }
        // SAFETY: d is a descendant of the supernode being factorized,
        // finished earlier in this task (or in a task that completed before
        // the top started); nobody writes it.
        let ld = unsafe { l.slice(dstart, md * nd) };
        target.clear();
        target.extend(
            sub.iter()
                .enumerate()
                .map(|(ii, &r)| if ii < pmid { r as usize - c0 } else { map[r as usize] as usize }),
        );
        let base = nd + p0;
        let (rows, width) = (q - jlo, jhi - jlo);
        if rows * width * nd > DENSE_UPDATE {
            // T = L_d[rows, :] · L_d[columns, :]ᵀ, `DENSE_BLOCK` columns at a
            // time (a bounded buffer, and only the rows at or below each
            // block), then scatter its lower trapezoid.
            let ld_mat = MatRef::from_column_major_slice(ld, md, nd);
            for ja in (jlo..jhi).step_by(DENSE_BLOCK) {
                let jb = (ja + DENSE_BLOCK).min(jhi);
                let (rows, width) = (q - ja, jb - ja);
                let lhs = ld_mat.subrows(base + ja, rows);
                let t = &mut tmp[..rows * width];
                matmul(
                    MatMut::from_column_major_slice_mut(t, rows, width),
                    Accum::Replace,
                    lhs,
                    lhs.subrows(0, width).transpose(),
                    1.0,
                    Par::Seq,
                );
                for jj in ja..jb {
                    let c = target[jj] - cols.start;
                    let col = &mut ls[c * m..(c + 1) * m];
                    let tc = &t[(jj - ja) * rows..(jj - ja + 1) * rows];
                    for ii in jj..q {
                        col[target[ii]] -= tc[ii - ja];
                    }
                }
            }
        } else {
            update_small(ls, m, cols.start, ld, md, nd, base, q, jlo..jhi, target, tmp);
        }
    }
}

/// The update of one descendant block, four target columns at a time:
/// `ls[target[i], target[j] − col0] -= Σ_c ld[base+i, c] · ld[base+j, c]`
/// for `j` in `js`, `i ≥ j`.
#[inline(always)]
fn update_small(
    ls: &mut [f64],
    m: usize,
    col0: usize,
    ld: &[f64],
    md: usize,
    nd: usize,
    base: usize,
    q: usize,
    js: std::ops::Range<usize>,
    target: &[usize],
    tmp: &mut [f64],
) {
    let mut jb = js.start;
    while jb < js.end {
        let w = (js.end - jb).min(4);
        let len = q - jb;
        let t = &mut tmp[..4 * len];
        t.fill(0.0);
        {
            let (t0, rest) = t.split_at_mut(len);
            let (t1, rest) = rest.split_at_mut(len);
            let (t2, t3) = rest.split_at_mut(len);
            for c in 0..nd {
                let col = &ld[c * md + base + jb..(c + 1) * md];
                let col = &col[..len];
                if w == 4 {
                    let a = [col[0], col[1], col[2], col[3]];
                    for i in 0..len {
                        let v = col[i];
                        t0[i] = v.mul_add(a[0], t0[i]);
                        t1[i] = v.mul_add(a[1], t1[i]);
                        t2[i] = v.mul_add(a[2], t2[i]);
                        t3[i] = v.mul_add(a[3], t3[i]);
                    }
                } else {
                    for (tc, &a) in [&mut *t0, &mut *t1, &mut *t2].into_iter().zip(&col[..w]) {
                        for i in 0..len {
                            tc[i] = col[i].mul_add(a, tc[i]);
                        }
                    }
                }
            }
        }
        for c in 0..w {
            let dst = target[jb + c] - col0;
            let col = &mut ls[dst * m..(dst + 1) * m];
            let tc = &t[c * len..(c + 1) * len];
            for i in c..len {
                col[target[jb + i]] -= tc[i];
            }
        }
        jb += w;
    }
}

/// Cholesky of the `ns × ns` diagonal block of the `m × ns` panel and the
/// triangular solve of the rows below it. Returns the local column of a
/// non-positive pivot.
#[inline(always)]
fn factor_panel(
    ls: &mut [f64],
    m: usize,
    ns: usize,
    par: Par,
    stack: &mut MemBuffer,
) -> Result<(), usize> {
    if ns > DENSE_PANEL {
        let panel = MatMut::from_column_major_slice_mut(ls, m, ns);
        let (mut top, bottom) = panel.split_at_row_mut(ns);
        match cholesky_in_place(
            top.as_mut(),
            LltRegularization::default(),
            par,
            MemStack::new(stack),
            Default::default(),
        ) {
            Ok(_) => {}
            Err(LltError::NonPositivePivot { index }) => return Err(index),
        }
        solve_lower_triangular_in_place(top.as_ref(), bottom.transpose_mut(), par);
        return Ok(());
    }
    // Right-looking, column by column.
    for j in 0..ns {
        let (left, right) = ls.split_at_mut((j + 1) * m);
        let colj = &mut left[j * m..];
        let pivot = colj[j];
        if !(pivot > 0.0 && pivot.is_finite()) {
            return Err(j);
        }
        let dj = pivot.sqrt();
        colj[j] = dj;
        let inv = 1.0 / dj;
        for v in &mut colj[j + 1..] {
            *v *= inv;
        }
        for jj in j + 1..ns {
            let a = -colj[jj];
            let colk = &mut right[(jj - j - 1) * m..(jj - j) * m];
            for i in jj..m {
                colk[i] = colj[i].mul_add(a, colk[i]);
            }
        }
    }
    Ok(())
}

/// Forward or backward substitution over a list of supernodes (ascending;
/// the backward pass walks it in reverse), under CPU dispatch.
struct SolveRun<'a, const K: usize> {
    this: &'a Supernodal,
    l: &'a [f64],
    x: Shared,
    private: &'a mut [f64],
    sns: &'a [u32],
    forward: bool,
    par: Par,
}

impl<const K: usize> pulp::WithSimd for SolveRun<'_, K> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let sym = self.this;
        let mut tmp = vec![0.0; sym.max_pattern.max(sym.max_cols) * K];
        if self.forward {
            for &s in self.sns {
                forward::<K>(sym, s as usize, self.l, self.x, self.private, &mut tmp, self.par);
            }
        } else {
            for &s in self.sns.iter().rev() {
                backward::<K>(sym, s as usize, self.l, self.x, &mut tmp, self.par);
            }
        }
    }
}

/// Diagonal blocks at least this wide, and off-diagonal blocks with at
/// least this many entries, are solved and multiplied by faer's dense
/// kernels (parallel in the top); smaller ones by the loops below.
const DENSE_SOLVE: usize = 64;
const DENSE_SOLVE_PRODUCT: usize = 64 * 64;
/// Independent accumulators per column in the backward dot products (the
/// compiler does not reassociate floating-point sums by itself).
const LANES: usize = 8;

/// Applies `f` to the row-major `ns × K` block `xs` as a column-major
/// matrix (faer's triangular solves are fastest on column-major right-hand
/// sides), transposing through `tmp`.
#[inline(always)]
fn column_major<const K: usize>(xs: &mut [f64], tmp: &mut [f64], f: impl FnOnce(MatMut<'_, f64>)) {
    let ns = xs.len() / K;
    let t = &mut tmp[..ns * K];
    for (j, v) in xs.chunks_exact(K).enumerate() {
        for k in 0..K {
            t[k * ns + j] = v[k];
        }
    }
    f(MatMut::from_column_major_slice_mut(t, ns, K));
    for (j, v) in xs.chunks_exact_mut(K).enumerate() {
        for k in 0..K {
            v[k] = t[k * ns + j];
        }
    }
}

/// `x_s ← L_ss⁻¹ x_s`, then `x_r -= L_rs x_s` for the rows `r` below.
#[inline(always)]
fn forward<const K: usize>(
    sym: &Supernodal,
    s: usize,
    l: &[f64],
    x: Shared,
    private: &mut [f64],
    tmp: &mut [f64],
    par: Par,
) {
    let (c0, ns, pat, ls) = sym.block(s, l);
    let (nr, m) = (pat.len(), ns + pat.len());
    let dest = &sym.fwd_dest[sym.pat_ptr[s]..sym.pat_ptr[s + 1]];
    // SAFETY: rows c0 .. c0 + ns belong to s, which only this task touches.
    let xs = unsafe { x.slice_mut(c0 * K, ns * K) };
    let n = sym.n;
    // `x_d -= v` for the destination `d` of one pattern row.
    let mut sub = |d: u32, v: [f64; K]| {
        let d = d as usize;
        let row = if d < n {
            // SAFETY: row d is an ancestor of s in the same task (or s is
            // in the top, which runs alone): only this task touches it.
            unsafe { x.slice_mut(d * K, K) }
        } else {
            &mut private[(d - n) * K..(d - n + 1) * K]
        };
        for k in 0..K {
            row[k] -= v[k];
        }
    };
    let block = MatRef::from_column_major_slice(ls, m, ns);
    if ns >= DENSE_SOLVE {
        column_major::<K>(xs, tmp, |t| {
            solve_lower_triangular_in_place(block.subrows(0, ns), t, par);
        });
    } else {
        for j in 0..ns {
            let col = &ls[j * m..j * m + ns];
            let inv = 1.0 / col[j];
            let v: [f64; K] = std::array::from_fn(|k| xs[j * K + k] * inv);
            xs[j * K..j * K + K].copy_from_slice(&v);
            for i in j + 1..ns {
                for k in 0..K {
                    xs[i * K + k] = (-col[i]).mul_add(v[k], xs[i * K + k]);
                }
            }
        }
    }
    if nr == 0 {
        return;
    }
    if ns == 1 {
        let v: [f64; K] = std::array::from_fn(|k| xs[k]);
        for (&c, &d) in ls[1..m].iter().zip(dest) {
            sub(d, std::array::from_fn(|k| c * v[k]));
        }
    } else if nr * ns >= DENSE_SOLVE_PRODUCT {
        let t = &mut tmp[..nr * K];
        matmul(
            MatMut::from_row_major_slice_mut(t, nr, K),
            Accum::Replace,
            block.subrows(ns, nr),
            MatRef::from_row_major_slice(xs, ns, K),
            1.0,
            par,
        );
        for (t, &d) in t.chunks_exact(K).zip(dest) {
            sub(d, std::array::from_fn(|k| t[k]));
        }
    } else {
        // One plane of `nr` per column: the axpys vectorize along rows.
        let planes = &mut tmp[..nr * K];
        planes.fill(0.0);
        for j in 0..ns {
            let col = &ls[j * m + ns..(j + 1) * m];
            for (k, plane) in planes.chunks_exact_mut(nr).enumerate() {
                let v = xs[j * K + k];
                for (p, &c) in plane.iter_mut().zip(col) {
                    *p = c.mul_add(v, *p);
                }
            }
        }
        for (r, &d) in dest.iter().enumerate() {
            sub(d, std::array::from_fn(|k| planes[k * nr + r]));
        }
    }
}

/// `x_s -= L_rsᵀ x_r` for the rows `r` below, then `x_s ← L_ssᵀ⁻¹ x_s`.
#[inline(always)]
fn backward<const K: usize>(
    sym: &Supernodal,
    s: usize,
    l: &[f64],
    x: Shared,
    tmp: &mut [f64],
    par: Par,
) {
    let (c0, ns, pat, ls) = sym.block(s, l);
    let (nr, m) = (pat.len(), ns + pat.len());
    let block = MatRef::from_column_major_slice(ls, m, ns);
    // SAFETY: rows below s are its ancestors, final before s is reached.
    let row = |r: u32| unsafe { x.slice(r as usize * K, K) };
    let dense = nr * ns >= DENSE_SOLVE_PRODUCT;
    let gathered = &mut tmp[..nr * K];
    if dense {
        for (t, &r) in gathered.chunks_exact_mut(K).zip(pat) {
            t.copy_from_slice(row(r));
        }
    } else {
        for (i, &r) in pat.iter().enumerate() {
            let v = row(r);
            for k in 0..K {
                gathered[k * nr + i] = v[k];
            }
        }
    }
    // SAFETY: rows c0 .. c0 + ns belong to s, which only this task touches.
    let xs = unsafe { x.slice_mut(c0 * K, ns * K) };
    if dense {
        matmul(
            MatMut::from_row_major_slice_mut(xs, ns, K),
            Accum::Add,
            block.subrows(ns, nr).transpose(),
            MatRef::from_row_major_slice(gathered, nr, K),
            -1.0,
            par,
        );
    } else if nr > 0 {
        let split = nr - nr % LANES;
        for j in 0..ns {
            let col = &ls[j * m + ns..(j + 1) * m];
            for (k, plane) in gathered.chunks_exact(nr).enumerate() {
                let mut acc = [0.0; LANES];
                for (c, p) in col[..split].chunks_exact(LANES).zip(plane.chunks_exact(LANES)) {
                    for i in 0..LANES {
                        acc[i] = c[i].mul_add(p[i], acc[i]);
                    }
                }
                let mut sum = acc.iter().sum::<f64>();
                for (c, p) in col[split..].iter().zip(&plane[split..]) {
                    sum = c.mul_add(*p, sum);
                }
                xs[j * K + k] -= sum;
            }
        }
    }
    if ns >= DENSE_SOLVE {
        column_major::<K>(xs, tmp, |t| {
            solve_upper_triangular_in_place(block.subrows(0, ns).transpose(), t, par);
        });
    } else {
        for j in (0..ns).rev() {
            let col = &ls[j * m..j * m + ns];
            let mut v: [f64; K] = std::array::from_fn(|k| xs[j * K + k]);
            for i in j + 1..ns {
                for k in 0..K {
                    v[k] = (-col[i]).mul_add(xs[i * K + k], v[k]);
                }
            }
            let inv = 1.0 / col[j];
            for k in 0..K {
                xs[j * K + k] = v[k] * inv;
            }
        }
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
