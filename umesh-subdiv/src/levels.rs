//! Level assignments: repair to a legal assignment (neighbours differ by at
//! most one level), and initialization of new micro-vertices' displacements
//! from their parents (Dou et al. 2024, §3.3 step 2).

use umesh_core::{
    EdgeTopology, MicroTopology, TriMesh,
    micro::{MAX_LEVEL, edge_point, edge_position, umajor_index},
};

/// Raises faces until no two faces sharing an edge differ by more than one
/// level (a face below `neighbour − 1` is raised to `neighbour − 1`), and
/// clamps levels to [`MAX_LEVEL`]. Returns the number of faces raised.
///
/// # Panics
/// When `levels` does not have one entry per face or an index is out of range.
pub fn repair_levels(mesh: &TriMesh, levels: &mut [u8]) -> usize {
    repair_levels_on(&EdgeTopology::new(mesh), levels)
}

/// [`repair_levels`] on a mesh's edge topology, built once by a caller
/// that repairs many assignments of the same mesh.
///
/// # Panics
/// When `levels` does not have one entry per face of `topo`.
pub fn repair_levels_on(topo: &EdgeTopology, levels: &mut [u8]) -> usize {
    assert_eq!(levels.len(), topo.face_edges.len(), "one level per face");
    for l in levels.iter_mut() {
        *l = (*l).min(MAX_LEVEL);
    }
    let mut raised = vec![false; levels.len()];
    // Worklist of edges to re-check; a raise re-queues the face's edges.
    let mut work: Vec<u32> = (0..topo.edge_count() as u32).collect();
    while let Some(e) = work.pop() {
        let hes = topo.half_edges(e as usize);
        let top = hes.iter().map(|&h| levels[(h / 3) as usize]).max().unwrap_or(0);
        for &h in hes {
            let f = (h / 3) as usize;
            if levels[f] + 1 < top {
                levels[f] = top - 1;
                raised[f] = true;
                work.extend(topo.face_edges[f].iter().copied().filter(|&x| x != umesh_core::NONE));
            }
        }
    }
    raised.iter().filter(|&&r| r).count()
}

/// Sets the displacement of every micro-vertex with id ≥ `first_new` to
/// the mean of its two parents' (ids are level-major, so parents come
/// first).
///
/// # Panics
/// When `d` is shorter than the topology's vertex count.
pub fn init_new_displacements(topo: &MicroTopology, d: &mut [f32], first_new: usize) {
    assert!(d.len() >= topo.vertex_count(), "one displacement per micro-vertex");
    for id in first_new..topo.vertex_count() {
        if let Some([a, b]) = topo.parents(id as u32) {
            d[id] = 0.5 * (d[a as usize] + d[b as usize]);
        }
    }
}

/// Per-micro-vertex values of `src` carried to `dst`, another level
/// assignment of the same base mesh: each `dst` vertex takes the value of
/// `src`'s piecewise-linear field at its point. Where `src` is at least as
/// fine the value is copied; where it is coarser it is interpolated over the
/// `src` micro-triangle that holds the point (for one level, the mean of the
/// two parents: the paper's initialization). On an edge that `src`
/// decimates, the field is the coarser grid's along that edge (an odd edge
/// slot reads the mean of its two even neighbours, not the vertex it snaps
/// to), so an affine field is reproduced exactly everywhere.
///
/// # Panics
/// When the two topologies do not share a base mesh (face count) or `values`
/// does not have one entry per `src` micro-vertex.
pub fn resample<T>(src: &MicroTopology, values: &[T], dst: &MicroTopology) -> Vec<T>
where
    T: Copy + Default + std::ops::Mul<f32, Output = T> + std::ops::Add<Output = T>,
{
    let (sl, dl) = (src.levels(), dst.levels());
    assert_eq!(sl.len(), dl.len(), "the same base mesh");
    assert_eq!(values.len(), src.vertex_count(), "one value per source micro-vertex");
    let mut out = vec![T::default(); dst.vertex_count()];
    let mut done = vec![false; dst.vertex_count()];
    for f in 0..dl.len() {
        let (ld, ls) = (dl[f], sl[f]);
        let nd = 1u32 << ld;
        let ids = dst.face_vertices(f);
        let ns = 1u32 << ls;
        let flags = src.primitive_flags(f);
        let at = |u: u32, v: u32| -> T {
            let value = |u: u32, v: u32| values[src.vertex_id(f, u, v) as usize];
            match edge_position(u, v, ns) {
                Some((k, i)) if flags & (1 << k) != 0 && i % 2 == 1 => {
                    let (a, b) = (edge_point(k, i - 1, ns), edge_point(k, i + 1, ns));
                    value(a.0, a.1) * 0.5 + value(b.0, b.1) * 0.5
                }
                _ => value(u, v),
            }
        };
        for u in 0..=nd {
            for v in 0..=nd - u {
                let edge = edge_position(u, v, nd);
                // A slot of an edge this face decimates holds the vertex it
                // snaps to, which is not at this point.
                if let Some((k, i)) = edge
                    && dst.primitive_flags(f) & (1 << k) != 0
                    && i % 2 == 1
                {
                    continue;
                }
                let id = ids[umajor_index(u, v, ld)] as usize;
                if done[id] {
                    continue;
                }
                done[id] = true;
                out[id] = if ls >= ld {
                    at(u << (ls - ld), v << (ls - ld))
                } else {
                    let s = ld - ls;
                    let scale = 1.0 / (1u32 << s) as f32;
                    let mask = (1u32 << s) - 1;
                    let (ui, vi) = (u >> s, v >> s);
                    let (fu, fv) = ((u & mask) as f32 * scale, (v & mask) as f32 * scale);
                    if u & mask == 0 && v & mask == 0 {
                        at(ui, vi)
                    } else if (u & mask) + (v & mask) <= mask + 1 {
                        at(ui, vi) * (1.0 - fu - fv) + at(ui + 1, vi) * fu + at(ui, vi + 1) * fv
                    } else {
                        at(ui + 1, vi + 1) * (fu + fv - 1.0)
                            + at(ui + 1, vi) * (1.0 - fv)
                            + at(ui, vi + 1) * (1.0 - fu)
                    }
                };
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::zoo;

    #[test]
    fn repair_makes_any_assignment_legal() {
        let mesh = zoo::torus(6, 5);
        let mut levels = vec![0u8; mesh.face_count()];
        levels[7] = 5;
        let raised = repair_levels(&mesh, &mut levels);
        assert!(raised > 3);
        assert!(MicroTopology::new(&mesh, levels.clone()).is_ok());
        assert_eq!(levels[7], 5);
        assert_eq!(repair_levels(&mesh, &mut levels), 0);
    }

    #[test]
    fn new_vertices_interpolate_parents() {
        let mesh = zoo::tetrahedron();
        let coarse = MicroTopology::uniform(&mesh, 1).unwrap();
        let fine = MicroTopology::uniform(&mesh, 2).unwrap();
        let mut d = vec![0.0f32; fine.vertex_count()];
        for (i, x) in d.iter_mut().take(coarse.vertex_count()).enumerate() {
            *x = i as f32;
        }
        init_new_displacements(&fine, &mut d, coarse.vertex_count());
        for id in coarse.vertex_count()..fine.vertex_count() {
            let [a, b] = fine.parents(id as u32).unwrap();
            assert_eq!(d[id], 0.5 * (d[a as usize] + d[b as usize]));
        }
    }
}
