//! Cleanup: the repairs that can be made without changing the shape, each
//! counted in a [`CleanupReport`].
//!
//! Order: drop faces with out-of-range indices or non-finite corners; weld
//! vertices (bit-identical positions, or within ε); drop degenerate faces
//! (repeated index or zero area) and duplicate faces (same three vertices in
//! either orientation, the first is kept); drop unreferenced vertices
//! (order of the rest kept); orient each edge-connected patch consistently
//! where it is orientable, and closed patches outward.

use crate::validate::orientation_parity;
use crate::{EdgeTopology, TriMesh};
use glam::Vec3;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Options of [`cleanup()`].
#[derive(Clone, Debug, PartialEq)]
pub struct CleanupParams {
    /// Weld vertices at equal positions (or within `weld_epsilon`).
    pub weld: bool,
    /// Weld vertices closer than this (Euclidean, inclusive); `None` welds
    /// only bit-identical positions (with `-0.0 == 0.0`).
    pub weld_epsilon: Option<f32>,
    /// Orient every orientable edge-connected patch consistently.
    pub orient: bool,
    /// Flip closed, consistently oriented patches of negative volume.
    pub outward: bool,
}

impl Default for CleanupParams {
    fn default() -> Self {
        Self { weld: true, weld_epsilon: None, orient: true, outward: true }
    }
}

/// What [`cleanup()`] changed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Faces dropped for an out-of-range index.
    pub out_of_range_faces: usize,
    /// Faces dropped for a NaN or infinite corner.
    pub non_finite_faces: usize,
    /// Vertices merged into another by welding.
    pub vertices_welded: usize,
    /// Faces dropped for a repeated index or zero area.
    pub degenerate_faces: usize,
    /// Faces dropped as duplicates of an earlier face.
    pub duplicate_faces: usize,
    /// Vertices dropped because no face referenced them.
    pub unreferenced_vertices: usize,
    /// Faces whose orientation was reversed.
    pub faces_flipped: usize,
    /// Edge-connected patches that could not be oriented (Möbius-like).
    pub non_orientable_patches: usize,
}

impl CleanupReport {
    /// Whether cleanup changed nothing (a non-orientable patch is a
    /// finding, not a change).
    #[must_use]
    pub fn is_noop(&self) -> bool {
        Self { non_orientable_patches: 0, ..self.clone() } == Self::default()
    }
}

/// Cleans `mesh` in place; see the module docs for the steps.
pub fn cleanup(mesh: &mut TriMesh, params: &CleanupParams) -> CleanupReport {
    let mut r = CleanupReport::default();
    let nv = mesh.positions.len();
    let before = mesh.triangles.len();
    mesh.triangles.retain(|t| t.iter().all(|&i| (i as usize) < nv));
    r.out_of_range_faces = before - mesh.triangles.len();
    let before = mesh.triangles.len();
    let positions = &mesh.positions;
    mesh.triangles.retain(|t| t.iter().all(|&i| positions[i as usize].is_finite()));
    r.non_finite_faces = before - mesh.triangles.len();

    if params.weld {
        r.vertices_welded = weld(mesh, params.weld_epsilon);
    }

    let before = mesh.triangles.len();
    let positions = &mesh.positions;
    mesh.triangles.retain(|&[a, b, c]| {
        if a == b || b == c || a == c {
            return false;
        }
        let (pa, pb, pc) = (
            positions[a as usize].as_dvec3(),
            positions[b as usize].as_dvec3(),
            positions[c as usize].as_dvec3(),
        );
        (pb - pa).cross(pc - pa) != glam::DVec3::ZERO
    });
    r.degenerate_faces = before - mesh.triangles.len();

    let before = mesh.triangles.len();
    let mut seen: FastMap<[u32; 3], ()> = FastMap::default();
    mesh.triangles.retain(|t| {
        let mut k = *t;
        k.sort_unstable();
        seen.insert(k, ()).is_none()
    });
    r.duplicate_faces = before - mesh.triangles.len();

    r.unreferenced_vertices = drop_unreferenced(mesh);

    if params.orient {
        orient(mesh, params.outward, &mut r);
    }
    r
}

/// Merges vertices with equal positions (`epsilon = None`: bit-identical,
/// with `-0.0 == 0.0`) or within `epsilon` of an earlier kept vertex, and
/// remaps the triangles. The first vertex of each group is kept at its
/// position; merged vertices stay in the array, unreferenced. Returns the
/// number of vertices merged away.
pub fn weld(mesh: &mut TriMesh, epsilon: Option<f32>) -> usize {
    let remap = match epsilon {
        Some(eps) if eps > 0.0 => weld_map_epsilon(&mesh.positions, eps),
        _ => weld_map_exact(&mesh.positions),
    };
    let merged = remap.iter().enumerate().filter(|&(i, &j)| i as u32 != j).count();
    for t in &mut mesh.triangles {
        for i in t {
            *i = remap[*i as usize];
        }
    }
    merged
}

fn key(p: Vec3) -> [u32; 3] {
    // Adding 0.0 turns -0.0 into +0.0 and leaves everything else alone.
    [(p.x + 0.0).to_bits(), (p.y + 0.0).to_bits(), (p.z + 0.0).to_bits()]
}

fn weld_map_exact(positions: &[Vec3]) -> Vec<u32> {
    let mut first: FastMap<[u32; 3], u32> = FastMap::default();
    first.reserve(positions.len());
    positions.iter().enumerate().map(|(i, &p)| *first.entry(key(p)).or_insert(i as u32)).collect()
}

fn weld_map_epsilon(positions: &[Vec3], eps: f32) -> Vec<u32> {
    // Greedy clustering on a grid of cell size eps: a vertex joins the first
    // kept vertex within eps, searched in its 27 neighbouring cells, so a
    // group never drifts further than eps from its representative.
    let cell = |p: Vec3| (p / eps).floor().as_ivec3();
    let mut grid: FastMap<[i32; 3], Vec<u32>> = FastMap::default();
    let mut remap = Vec::with_capacity(positions.len());
    for (i, &p) in positions.iter().enumerate() {
        if !p.is_finite() {
            remap.push(i as u32);
            continue;
        }
        let c = cell(p);
        let mut found = None;
        'search: for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let list = grid.get(&[c.x + dx, c.y + dy, c.z + dz]);
                    let near = list.and_then(|l| {
                        l.iter().copied().find(|&j| positions[j as usize].distance(p) <= eps)
                    });
                    if near.is_some() {
                        found = near;
                        break 'search;
                    }
                }
            }
        }
        match found {
            Some(j) => remap.push(j),
            None => {
                grid.entry([c.x, c.y, c.z]).or_default().push(i as u32);
                remap.push(i as u32);
            }
        }
    }
    remap
}

/// Removes vertices that no triangle references; returns how many.
fn drop_unreferenced(mesh: &mut TriMesh) -> usize {
    let mut new_id = vec![u32::MAX; mesh.positions.len()];
    for t in &mesh.triangles {
        for &i in t {
            new_id[i as usize] = 0;
        }
    }
    let mut next = 0u32;
    let mut kept = Vec::with_capacity(mesh.positions.len());
    for (i, id) in new_id.iter_mut().enumerate() {
        if *id == 0 {
            *id = next;
            next += 1;
            kept.push(mesh.positions[i]);
        }
    }
    let dropped = mesh.positions.len() - kept.len();
    mesh.positions = kept;
    for t in &mut mesh.triangles {
        for i in t {
            *i = new_id[*i as usize];
        }
    }
    dropped
}

fn orient(mesh: &mut TriMesh, outward: bool, r: &mut CleanupReport) {
    let topo = EdgeTopology::new(mesh);
    let nf = mesh.triangles.len();
    let patches = orientation_parity(mesh, &topo, &vec![true; nf]);
    let np = patches.orientable.len();
    r.non_orientable_patches = patches.orientable.iter().filter(|&&o| !o).count();
    // A non-orientable patch keeps its faces as they are.
    let mut flip: Vec<bool> =
        (0..nf).map(|f| patches.orientable[patches.patch[f] as usize] && patches.flip[f]).collect();
    if outward {
        // Closed patches (every edge shared by exactly two of its faces)
        // with negative volume after orientation are turned inside out.
        let mut open = vec![false; np];
        for e in 0..topo.edge_count() {
            if topo.valence(e) != 2 {
                for &he in topo.half_edges(e) {
                    open[patches.patch[(he / 3) as usize] as usize] = true;
                }
            }
        }
        let mut volume = vec![0f64; np];
        for f in 0..nf {
            let [a, b, c] = mesh.corners(f);
            let v = a.dot(b.cross(c));
            volume[patches.patch[f] as usize] += if flip[f] { -v } else { v };
        }
        for f in 0..nf {
            let p = patches.patch[f] as usize;
            if patches.orientable[p] && !open[p] && volume[p] < 0.0 {
                flip[f] = !flip[f];
            }
        }
    }
    for (t, &fl) in mesh.triangles.iter_mut().zip(&flip) {
        if fl {
            t.swap(1, 2);
            r.faces_flipped += 1;
        }
    }
}

/// FxHash (rustc's hasher): much faster than SipHash for integer keys, and
/// nothing here is exposed to adversarial hash flooding that matters.
#[derive(Default, Clone, Copy)]
pub(crate) struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.write_u64(u64::from(i));
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }
    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64);
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

pub(crate) type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<FxHasher>>;

/// Makes `mesh` edge- and vertex-manifold: on every edge with more than two
/// faces, faces beyond the first consistently oriented pair are dropped;
/// then every vertex whose faces form several fans is split into one copy
/// per fan. Returns `(faces dropped, vertex copies added)`.
pub fn make_manifold(mesh: &mut TriMesh) -> (usize, usize) {
    let topo = EdgeTopology::new(mesh);
    let mut drop = vec![false; mesh.triangles.len()];
    for e in 0..topo.edge_count() {
        let hes = topo.half_edges(e);
        if hes.len() <= 2 {
            continue;
        }
        let live: Vec<u32> = hes.iter().copied().filter(|&h| !drop[(h / 3) as usize]).collect();
        if live.len() <= 2 {
            continue;
        }
        // Keep the first face and the first later face running the other way.
        let first = live[0];
        let dir = EdgeTopology::is_forward(mesh, first);
        let partner = live[1..].iter().copied().find(|&h| EdgeTopology::is_forward(mesh, h) != dir);
        for &h in &live[1..] {
            if Some(h) != partner {
                drop[(h / 3) as usize] = true;
            }
        }
    }
    let dropped = drop.iter().filter(|&&d| d).count();
    let mut k = 0;
    mesh.triangles.retain(|_| {
        k += 1;
        !drop[k - 1]
    });
    (dropped, split_fans(mesh))
}

/// Splits vertices whose incident faces form several edge-connected fans.
fn split_fans(mesh: &mut TriMesh) -> usize {
    let topo = EdgeTopology::new(mesh);
    let nf = mesh.triangles.len();
    let mut fans = crate::DisjointSets::new(3 * nf);
    for e in 0..topo.edge_count() {
        let [lo, hi] = topo.edges[e];
        let corner = |he: u32, v: u32| {
            let f = he / 3;
            3 * f + mesh.triangles[f as usize].iter().position(|&x| x == v).unwrap_or(0) as u32
        };
        for w in topo.half_edges(e).windows(2) {
            fans.union(corner(w[0], lo), corner(w[1], lo));
            fans.union(corner(w[0], hi), corner(w[1], hi));
        }
    }
    let nv = mesh.positions.len();
    let mut first_root = vec![u32::MAX; nv];
    let mut copies: FastMap<u32, u32> = FastMap::default();
    let mut added = 0;
    for f in 0..nf {
        for k in 0..3 {
            let v = mesh.triangles[f][k];
            let root = fans.find(3 * f as u32 + k as u32);
            let slot = &mut first_root[v as usize];
            if *slot == u32::MAX {
                *slot = root;
            } else if *slot != root {
                let id = *copies.entry(root).or_insert_with(|| {
                    mesh.positions.push(mesh.positions[v as usize]);
                    added += 1;
                    (mesh.positions.len() - 1) as u32
                });
                mesh.triangles[f][k] = id;
            }
        }
    }
    added
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{validate, zoo};

    #[test]
    fn cleanup_makes_every_zoo_mesh_clean() {
        for (name, mut mesh) in zoo::all() {
            let before = validate(&mesh);
            let report = cleanup(&mut mesh, &CleanupParams::default());
            let after = validate(&mesh);
            assert!(after.is_clean(), "{name}: {after:?}");
            assert_eq!(after.vertices, after.referenced_vertices, "{name}");
            if before.is_clean() && before.is_watertight() && mesh.signed_volume() > 0.0 {
                assert!(report.is_noop(), "{name}: {report:?}");
            }
            // Cleanup is idempotent.
            let again = cleanup(&mut mesh, &CleanupParams::default());
            assert!(again.is_noop(), "{name}: {again:?}");
        }
    }

    #[test]
    fn welding_closes_the_split_cube() {
        let mut m = zoo::duplicated_vertices();
        let r = cleanup(&mut m, &CleanupParams::default());
        assert_eq!(r.vertices_welded, 16);
        assert_eq!(r.unreferenced_vertices, 16);
        assert!(validate(&m).is_watertight());
    }

    #[test]
    fn flipped_face_and_inside_out_are_fixed() {
        let mut m = zoo::flipped_face();
        let r = cleanup(&mut m, &CleanupParams::default());
        assert_eq!(r.faces_flipped, 1);
        assert!(validate(&m).is_watertight());
        assert!(m.signed_volume() > 0.0);

        let mut inside_out = zoo::cube();
        inside_out.flip();
        let r = cleanup(&mut inside_out, &CleanupParams::default());
        assert_eq!(r.faces_flipped, 12);
        assert!(inside_out.signed_volume() > 0.0);
    }

    #[test]
    fn degenerate_duplicate_and_invalid_faces_are_dropped() {
        let mut m = zoo::zero_area();
        assert_eq!(cleanup(&mut m, &CleanupParams::default()).degenerate_faces, 1);
        let mut m = zoo::duplicate_face();
        assert_eq!(cleanup(&mut m, &CleanupParams::default()).duplicate_faces, 1);
        assert!(validate(&m).is_watertight());
        let mut m = zoo::tetrahedron();
        m.triangles.push([0, 1, 7]);
        m.positions.push(Vec3::NAN);
        m.triangles.push([0, 1, 4]);
        let r = cleanup(&mut m, &CleanupParams::default());
        assert_eq!((r.out_of_range_faces, r.non_finite_faces, r.unreferenced_vertices), (1, 1, 1));
    }

    #[test]
    fn make_manifold_fixes_books_and_hourglasses() {
        let mut book = zoo::book();
        assert_eq!(make_manifold(&mut book).0, 1);
        assert!(validate(&book).is_manifold());
        let mut hourglass = zoo::hourglass();
        assert_eq!(make_manifold(&mut hourglass), (0, 1));
        let r = validate(&hourglass);
        assert!(r.is_manifold() && r.is_watertight(), "{r:?}");
        assert_eq!(r.components, 2);
        for (name, mut m) in zoo::all() {
            make_manifold(&mut m);
            assert!(validate(&m).is_manifold(), "{name}");
        }
    }

    #[test]
    fn mobius_is_left_alone_but_counted() {
        let mut m = zoo::mobius();
        let r = cleanup(&mut m, &CleanupParams::default());
        assert_eq!(r.non_orientable_patches, 1);
        assert_eq!(r.faces_flipped, 0);
    }

    #[test]
    fn epsilon_weld_merges_near_vertices_only() {
        let mut m = TriMesh::new(
            vec![
                Vec3::ZERO,
                Vec3::new(1e-4, 0.0, 0.0),
                Vec3::X,
                Vec3::Y,
                Vec3::new(0.0, 1.0, 1e-2),
            ],
            vec![[0, 2, 3], [1, 2, 4]],
        );
        assert_eq!(weld(&mut m, Some(1e-3)), 1);
        assert_eq!(m.triangles[1], [0, 2, 4]);
    }
}
