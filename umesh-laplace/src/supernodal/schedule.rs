//! The parallel schedule: the elimination tree of supernodes cut into
//! *tasks* (unions of whole subtrees, balanced by flop estimate, handed to
//! threads heaviest first) and a *top* (every supernode above a cut), and
//! the check of the invariants every `SAFETY` argument of the factorization
//! and the solves rests on.

use super::{NONE, TASKS_PER_THREAD, TOP_CAP};
use crate::Error;
use std::collections::BinaryHeap;

/// Tasks, the top and their orders (see the module docs).
pub(super) struct Schedule {
    /// Supernodes of each task, ascending (descendants first).
    pub tasks: Vec<Vec<u32>>,
    /// Tasks by decreasing estimated factorization work.
    pub factor_order: Vec<u32>,
    /// Tasks by decreasing factor entries (the solve's work).
    pub solve_order: Vec<u32>,
    /// Supernodes above every task, ascending.
    pub top: Vec<u32>,
    /// Columns of the top supernodes, in slot order.
    pub top_cols: Vec<u32>,
    /// Slot of each top column in `top_cols` (`NONE` elsewhere).
    pub top_slot: Vec<u32>,
    /// Task label of every supernode (`NONE` for the top).
    pub owner: Vec<u32>,
}

/// Schedules the supernodes with parents `parent` (`NONE` for roots; a
/// parent is always above its child), estimated work `own`, column starts
/// `begin` and value starts `val_ptr`, of a matrix of order `n`, for
/// `threads` threads.
///
/// # Errors
/// A parent below its child, or a schedule that breaks an invariant.
pub(super) fn schedule(
    parent: &[u32],
    own: &[f64],
    begin: &[usize],
    val_ptr: &[usize],
    n: usize,
    threads: usize,
) -> Result<Schedule, Error> {
    let nsn = parent.len();
    let mut subtree = own.to_vec();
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
        let w: Vec<f64> = tasks.iter().map(|t| t.iter().map(|&s| work(s as usize)).sum()).collect();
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
    let s = Schedule { tasks, factor_order, solve_order, top, top_cols, top_slot, owner };
    check(&s, parent)?;
    Ok(s)
}

/// The invariants the `unsafe` blocks rely on: every supernode is in exactly
/// one task or in the top; a task holds every child of its supernodes (so
/// all their descendants); the top holds the parent of each of its own (so
/// all their ancestors).
fn check(s: &Schedule, parent: &[u32]) -> Result<(), Error> {
    let nsn = parent.len();
    let bad =
        |what: String| Err(Error::Factorization(format!("schedule invariant broken: {what}")));
    let mut place = vec![NONE; nsn];
    let top_label = u32::MAX - 1;
    for (t, task) in s.tasks.iter().enumerate() {
        for &sn in task {
            if place[sn as usize] != NONE {
                return bad(format!("supernode {sn} is in two places"));
            }
            place[sn as usize] = t as u32;
        }
    }
    for &sn in &s.top {
        if place[sn as usize] != NONE {
            return bad(format!("supernode {sn} is in a task and in the top"));
        }
        place[sn as usize] = top_label;
    }
    if let Some(sn) = place.iter().position(|&p| p == NONE) {
        return bad(format!("supernode {sn} is in no task and not in the top"));
    }
    for (sn, &p) in parent.iter().enumerate() {
        if p == NONE {
            continue;
        }
        let (mine, theirs) = (place[sn], place[p as usize]);
        if mine == top_label && theirs != top_label {
            return bad(format!("supernode {sn} is in the top but its parent {p} is not"));
        }
        if theirs != top_label && theirs != mine {
            return bad(format!("supernode {sn} is not in the task of its parent {p}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(tasks: Vec<Vec<u32>>, top: Vec<u32>) -> Schedule {
        Schedule {
            tasks,
            factor_order: Vec::new(),
            solve_order: Vec::new(),
            top,
            top_cols: Vec::new(),
            top_slot: Vec::new(),
            owner: Vec::new(),
        }
    }

    #[test]
    fn broken_schedules_are_refused() {
        // 0 → 2, 1 → 2, 2 → 3 (root).
        let parent = [2, 2, 3, NONE];
        assert!(check(&sched(vec![vec![0], vec![1]], vec![2, 3]), &parent).is_ok());
        assert!(check(&sched(vec![vec![0, 1, 2, 3]], vec![]), &parent).is_ok());
        // Missing, doubled, a child outside its parent's task, an ancestor
        // outside the top.
        assert!(check(&sched(vec![vec![0]], vec![2, 3]), &parent).is_err());
        assert!(check(&sched(vec![vec![0, 1], vec![1]], vec![2, 3]), &parent).is_err());
        assert!(check(&sched(vec![vec![0], vec![1, 2]], vec![3]), &parent).is_err());
        assert!(check(&sched(vec![vec![0, 1, 3]], vec![2]), &parent).is_err());
    }

    #[test]
    fn real_schedules_hold_the_invariants() {
        // A random forest: every schedule the cut produces passes the check.
        let mut rng = umesh_core::SplitMix64::new(5);
        for threads in [1, 2, 3, 8] {
            let nsn = 300;
            let parent: Vec<u32> = (0..nsn)
                .map(|s| {
                    if s + 1 == nsn || rng.below(10) == 0 {
                        NONE
                    } else {
                        (s + 1 + rng.below(nsn - s - 1)) as u32
                    }
                })
                .collect();
            let own: Vec<f64> = (0..nsn).map(|_| 1.0 + rng.unit() * 100.0).collect();
            let begin: Vec<usize> = (0..=nsn).collect();
            let val_ptr: Vec<usize> = (0..=nsn).collect();
            let s = schedule(&parent, &own, &begin, &val_ptr, nsn, threads).unwrap();
            assert!(check(&s, &parent).is_ok());
            assert!(threads == 1 || s.tasks.len() > 1);
        }
    }
}
