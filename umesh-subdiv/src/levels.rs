//! Level assignments: repair to a legal assignment (neighbours differ by at
//! most one level), and initialization of new micro-vertices' displacements
//! from their parents (Dou et al. 2024, §3.3 step 2).

use umesh_core::{EdgeTopology, MicroTopology, TriMesh, micro::MAX_LEVEL};

/// Raises faces until no two faces sharing an edge differ by more than one
/// level (a face below `neighbour − 1` is raised to `neighbour − 1`), and
/// clamps levels to [`MAX_LEVEL`]. Returns the number of faces raised.
///
/// # Panics
/// When `levels` does not have one entry per face or an index is out of range.
pub fn repair_levels(mesh: &TriMesh, levels: &mut [u8]) -> usize {
    assert_eq!(levels.len(), mesh.triangles.len(), "one level per face");
    for l in levels.iter_mut() {
        *l = (*l).min(MAX_LEVEL);
    }
    let topo = EdgeTopology::new(mesh);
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
