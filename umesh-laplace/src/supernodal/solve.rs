//! The triangular solves of interleaved multi-column right-hand sides:
//! forward over the tasks concurrently (rows of the top into private
//! buffers, summed afterwards), then the top; backward over the top, then
//! the tasks concurrently.

use super::{PERMUTE_CHUNK, Real, Shared, Supernodal};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;
use std::sync::Mutex;

/// Buffers of a solve, owned by the caller and reused across solves
/// (see [`crate::Reparam::from_differential_with`]).
#[derive(Clone, Debug, Default)]
pub struct SolveScratch {
    /// The permuted right-hand side.
    pub(super) xp: Vec<f64>,
    /// Per-task private rows of the top.
    pub(super) private: Vec<f64>,
    /// The same two for a factor in single precision.
    pub(super) xp32: Vec<f32>,
    pub(super) private32: Vec<f32>,
    /// Column groups of solves with more than four columns.
    group: Vec<f64>,
}

impl Supernodal {
    /// `x ← (PᵀLLᵀP)⁻¹ x` for row-major `n × k` data, with the factor `l`
    /// (the arithmetic in `l`'s type `T`, `x` rounded to it and back),
    /// in `scratch`'s buffers, or in buffers kept inside the solver between
    /// solves when `scratch` is `None` (a fresh 2 MB vector costs its page
    /// faults every time; a solve that finds them in use by another thread
    /// allocates its own).
    pub(crate) fn solve<T: Real>(
        &self,
        l: &[T],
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

    fn solve_in<T: Real>(&self, l: &[T], x: &mut [f64], k: usize, scratch: &mut SolveScratch) {
        let n = self.n;
        match k {
            0 => {}
            1 => self.solve_k::<T, 1>(l, x, scratch),
            2 => self.solve_k::<T, 2>(l, x, scratch),
            3 => self.solve_k::<T, 3>(l, x, scratch),
            4 => self.solve_k::<T, 4>(l, x, scratch),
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

    fn solve_k<T: Real, const K: usize>(&self, l: &[T], x: &mut [f64], scratch: &mut SolveScratch) {
        let (xp, private) = T::buffers(scratch);
        let n = self.n;
        xp.resize(n * K, T::ZERO);
        self.permute::<K, _, _>(xp, x, &self.perm, T::from_f64);
        let slots = self.top_cols.len() * K;
        let stride = slots.max(1);
        private.clear();
        private.resize(stride * self.tasks.len(), T::ZERO);
        let xs = Shared::new(xp);
        let solve_run = |sns: &[u32], private: &mut [T], forward: bool| {
            pulp::Arch::new().dispatch(SolveRun::<T, K> {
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
        let buffers: Vec<Mutex<&mut [T]>> = private.chunks_mut(stride).map(Mutex::new).collect();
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
            pulp::Arch::new().dispatch(SolveRun::<T, K> {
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
        self.permute::<K, _, _>(x, xp, &self.perm_inv, T::to_f64);
    }

    /// `dst[i] = convert(src[map[i]])` for rows of `K` values, on rayon's
    /// threads when the schedule is parallel.
    fn permute<const K: usize, A: Copy + Sync, B: Send>(
        &self,
        dst: &mut [B],
        src: &[A],
        map: &[u32],
        convert: impl Fn(A) -> B + Sync,
    ) {
        let rows = |(c, chunk): (usize, &mut [B])| {
            for (i, d) in chunk.chunks_exact_mut(K).enumerate() {
                let r = map[c * PERMUTE_CHUNK + i] as usize;
                for (d, &v) in d.iter_mut().zip(&src[r * K..r * K + K]) {
                    *d = convert(v);
                }
            }
        };
        if self.parallel {
            dst.par_chunks_mut(PERMUTE_CHUNK * K).enumerate().for_each(rows);
        } else {
            dst.chunks_mut(PERMUTE_CHUNK * K).enumerate().for_each(rows);
        }
    }
}

/// Forward or backward substitution over a list of supernodes (ascending;
/// the backward pass walks it in reverse), under CPU dispatch.
struct SolveRun<'a, T, const K: usize> {
    this: &'a Supernodal,
    l: &'a [T],
    x: Shared<'a, T>,
    private: &'a mut [T],
    sns: &'a [u32],
    forward: bool,
    par: Par,
}

impl<T: Real, const K: usize> pulp::WithSimd for SolveRun<'_, T, K> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let sym = self.this;
        let mut tmp = vec![T::ZERO; sym.max_pattern.max(sym.max_cols) * K];
        if self.forward {
            for &s in self.sns {
                forward::<T, K>(sym, s as usize, self.l, self.x, self.private, &mut tmp, self.par);
            }
        } else {
            for &s in self.sns.iter().rev() {
                backward::<T, K>(sym, s as usize, self.l, self.x, &mut tmp, self.par);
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
fn column_major<T: Real, const K: usize>(
    xs: &mut [T],
    tmp: &mut [T],
    f: impl FnOnce(MatMut<'_, T>),
) {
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
fn forward<T: Real, const K: usize>(
    sym: &Supernodal,
    s: usize,
    l: &[T],
    x: Shared<'_, T>,
    private: &mut [T],
    tmp: &mut [T],
    par: Par,
) {
    let (c0, ns, pat, ls) = sym.block(s, l);
    let (nr, m) = (pat.len(), ns + pat.len());
    let dest = &sym.fwd_dest[sym.pat_ptr[s]..sym.pat_ptr[s + 1]];
    // SAFETY: rows c0 .. c0 + ns belong to s, which only this task touches.
    let xs = unsafe { x.slice_mut(c0 * K, ns * K) };
    let n = sym.n;
    // `x_d -= v` for the destination `d` of one pattern row.
    let mut sub = |d: u32, v: [T; K]| {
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
        column_major::<T, K>(xs, tmp, |t| {
            solve_lower_triangular_in_place(block.subrows(0, ns), t, par);
        });
    } else {
        for j in 0..ns {
            let col = &ls[j * m..j * m + ns];
            let inv = T::ONE / col[j];
            let v: [T; K] = std::array::from_fn(|k| xs[j * K + k] * inv);
            xs[j * K..j * K + K].copy_from_slice(&v);
            for i in j + 1..ns {
                for k in 0..K {
                    xs[i * K + k] = (-col[i]).fma(v[k], xs[i * K + k]);
                }
            }
        }
    }
    if nr == 0 {
        return;
    }
    if ns == 1 {
        let v: [T; K] = std::array::from_fn(|k| xs[k]);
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
            T::ONE,
            par,
        );
        for (t, &d) in t.chunks_exact(K).zip(dest) {
            sub(d, std::array::from_fn(|k| t[k]));
        }
    } else {
        // One plane of `nr` per column: the axpys vectorize along rows.
        let planes = &mut tmp[..nr * K];
        planes.fill(T::ZERO);
        for j in 0..ns {
            let col = &ls[j * m + ns..(j + 1) * m];
            for (k, plane) in planes.chunks_exact_mut(nr).enumerate() {
                let v = xs[j * K + k];
                for (p, &c) in plane.iter_mut().zip(col) {
                    *p = c.fma(v, *p);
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
fn backward<T: Real, const K: usize>(
    sym: &Supernodal,
    s: usize,
    l: &[T],
    x: Shared<'_, T>,
    tmp: &mut [T],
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
            -T::ONE,
            par,
        );
    } else if nr > 0 {
        let split = nr - nr % LANES;
        for j in 0..ns {
            let col = &ls[j * m + ns..(j + 1) * m];
            for (k, plane) in gathered.chunks_exact(nr).enumerate() {
                let mut acc = [T::ZERO; LANES];
                for (c, p) in col[..split].chunks_exact(LANES).zip(plane.chunks_exact(LANES)) {
                    for i in 0..LANES {
                        acc[i] = c[i].fma(p[i], acc[i]);
                    }
                }
                let mut sum = acc.iter().copied().sum::<T>();
                for (c, p) in col[split..].iter().zip(&plane[split..]) {
                    sum = c.fma(*p, sum);
                }
                xs[j * K + k] -= sum;
            }
        }
    }
    if ns >= DENSE_SOLVE {
        column_major::<T, K>(xs, tmp, |t| {
            solve_upper_triangular_in_place(block.subrows(0, ns).transpose(), t, par);
        });
    } else {
        for j in (0..ns).rev() {
            let col = &ls[j * m..j * m + ns];
            let mut v: [T; K] = std::array::from_fn(|k| xs[j * K + k]);
            for i in j + 1..ns {
                for k in 0..K {
                    v[k] = (-col[i]).fma(xs[i * K + k], v[k]);
                }
            }
            let inv = T::ONE / col[j];
            for k in 0..K {
                xs[j * K + k] = v[k] * inv;
            }
        }
    }
}
