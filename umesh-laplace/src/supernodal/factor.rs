//! The numeric factorization: tasks concurrently (left-looking: a
//! supernode gathers its descendants' updates and writes only its own
//! block), then the top in order, whose wide supernodes split their updates
//! by target column between threads.

use super::{
    DENSE_BLOCK, DENSE_PANEL, DENSE_UPDATE, NONE, PARALLEL_COLUMNS, Shared, Supernodal, Update,
};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{
    LltError, LltRegularization, cholesky_in_place, cholesky_in_place_scratch,
};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Per-thread factorization scratch.
pub(super) struct FactorWs {
    /// Global row → row of the current supernode's block (or [`NONE`]).
    map: Vec<u32>,
    /// Target rows of one update.
    target: Vec<usize>,
    /// Update products.
    tmp: Vec<f64>,
    stack: MemBuffer,
}

impl Supernodal {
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
}

/// Factorization of a list of supernodes, in order, under CPU dispatch.
struct FactorRun<'a> {
    this: &'a Supernodal,
    sns: &'a [u32],
    values: &'a [f64],
    l: Shared<'a>,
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
    l: Shared<'_>,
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
    l: Shared<'a>,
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
    l: Shared<'_>,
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
