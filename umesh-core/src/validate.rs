//! Validation: everything that can be wrong with a triangle mesh, with the
//! indices of the offending elements.
//!
//! Definitions (the same as `shared/data/MANIFEST.md`'s):
//! - a *boundary edge* has one incident face, a *non-manifold edge* three or
//!   more; *boundary loops* are the connected components of the
//!   boundary-edge graph;
//! - a *non-manifold vertex* has incident faces forming more than one fan
//!   (faces linked through edges around the vertex), as at an hourglass tip;
//! - an *inconsistent edge* is an edge that two of its faces traverse in the
//!   same direction (a directed edge used twice);
//! - *components* are connected through shared vertices;
//! - *watertight* means no boundary edges, no non-manifold edges and no
//!   inconsistent edges;
//! - the Euler characteristic is `χ = V − E + F` over the referenced
//!   vertices and the faces without repeated indices; the genus
//!   `g = (2 − χ − loops) / 2` is given for a single-component, edge-manifold,
//!   orientable mesh with no out-of-range indices.

use crate::{DisjointSets, EdgeTopology, TriMesh};

/// What [`validate()`] found. Element lists are in increasing order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ValidationReport {
    /// Triangles in the mesh.
    pub faces: usize,
    /// Stored vertices.
    pub vertices: usize,
    /// Vertices referenced by at least one valid triangle.
    pub referenced_vertices: usize,
    /// Vertices with a NaN or infinite coordinate.
    pub non_finite_vertices: Vec<u32>,
    /// `(face, corner)` of indices past the end of the vertex array.
    pub out_of_range: Vec<(u32, u8)>,
    /// Faces with a repeated index or exactly zero area.
    pub degenerate_faces: Vec<u32>,
    /// `(face, earlier face)` pairs over the same three vertices, in either
    /// orientation.
    pub duplicate_faces: Vec<(u32, u32)>,
    /// Number of undirected edges.
    pub edges: usize,
    /// Edges with one incident face.
    pub boundary_edges: Vec<[u32; 2]>,
    /// Connected components of the boundary-edge graph.
    pub boundary_loops: usize,
    /// Edges with three or more incident faces.
    pub non_manifold_edges: Vec<[u32; 2]>,
    /// Vertices whose faces form more than one edge-connected fan.
    pub non_manifold_vertices: Vec<u32>,
    /// Edges traversed twice in the same direction.
    pub inconsistent_edges: Vec<[u32; 2]>,
    /// Connected components (through shared vertices).
    pub components: usize,
    /// Whether every edge-connected patch can be oriented consistently
    /// (false for a Möbius strip).
    pub orientable: bool,
    /// `V − E + F`.
    pub euler_characteristic: i64,
    /// The genus, where it is defined (see the module docs).
    pub genus: Option<u32>,
}

impl ValidationReport {
    /// Closed, edge-manifold and consistently oriented.
    #[must_use]
    pub fn is_watertight(&self) -> bool {
        self.boundary_edges.is_empty()
            && self.non_manifold_edges.is_empty()
            && self.inconsistent_edges.is_empty()
            && self.out_of_range.is_empty()
            && self.faces > 0
            && self.edges > 0
    }

    /// Every edge has one or two faces and every vertex a single fan.
    #[must_use]
    pub fn is_manifold(&self) -> bool {
        self.non_manifold_edges.is_empty()
            && self.non_manifold_vertices.is_empty()
            && self.out_of_range.is_empty()
    }

    /// No element is invalid: finite coordinates, indices in range, no
    /// degenerate or duplicate faces.
    #[must_use]
    pub fn is_clean(&self) -> bool {
        self.non_finite_vertices.is_empty()
            && self.out_of_range.is_empty()
            && self.degenerate_faces.is_empty()
            && self.duplicate_faces.is_empty()
    }
}

/// Validates `mesh` as it is (no welding: weld first to validate the
/// topology of positions, as `umesh info` does).
#[must_use]
pub fn validate(mesh: &TriMesh) -> ValidationReport {
    let nv = mesh.positions.len();
    let nf = mesh.triangles.len();
    let mut r = ValidationReport { faces: nf, vertices: nv, ..Default::default() };

    r.non_finite_vertices =
        (0..nv as u32).filter(|&v| !mesh.positions[v as usize].is_finite()).collect();
    let mut valid = vec![true; nf];
    for (f, t) in mesh.triangles.iter().enumerate() {
        for (k, &i) in t.iter().enumerate() {
            if i as usize >= nv {
                r.out_of_range.push((f as u32, k as u8));
                valid[f] = false;
            }
        }
    }
    let mut repeated = vec![false; nf];
    for f in 0..nf {
        if !valid[f] {
            continue;
        }
        let [a, b, c] = mesh.triangles[f];
        repeated[f] = a == b || b == c || a == c;
        if repeated[f] || mesh.face_cross(f) == glam::DVec3::ZERO {
            r.degenerate_faces.push(f as u32);
        }
    }
    r.duplicate_faces = duplicates(mesh, &valid);

    let topo = EdgeTopology::new(mesh);
    r.edges = topo.edge_count();
    let mut boundary = DisjointSets::new(nv);
    let mut on_boundary = vec![false; nv];
    for e in 0..topo.edge_count() {
        let [a, b] = topo.edges[e];
        let hes = topo.half_edges(e);
        match hes.len() {
            1 => {
                r.boundary_edges.push([a, b]);
                boundary.union(a, b);
                on_boundary[a as usize] = true;
                on_boundary[b as usize] = true;
            }
            2 => {}
            _ => r.non_manifold_edges.push([a, b]),
        }
        let forward = hes.iter().filter(|&&h| EdgeTopology::is_forward(mesh, h)).count();
        if forward > 1 || hes.len() - forward > 1 {
            r.inconsistent_edges.push([a, b]);
        }
    }
    r.boundary_loops = count_roots(&mut boundary, &on_boundary);

    let mut referenced = vec![false; nv];
    let mut connected = DisjointSets::new(nv);
    for (f, t) in mesh.triangles.iter().enumerate() {
        if valid[f] {
            referenced[t[0] as usize] = true;
            referenced[t[1] as usize] = true;
            referenced[t[2] as usize] = true;
            connected.union(t[0], t[1]);
            connected.union(t[0], t[2]);
        }
    }
    r.referenced_vertices = referenced.iter().filter(|&&u| u).count();
    r.components = count_roots(&mut connected, &referenced);
    r.non_manifold_vertices = non_manifold_vertices(mesh, &topo, &valid);
    r.orientable = orientation_parity(mesh, &topo, &valid).orientable.iter().all(|&o| o);

    let faces_counted = (0..nf).filter(|&f| valid[f] && !repeated[f]).count();
    r.euler_characteristic = r.referenced_vertices as i64 - r.edges as i64 + faces_counted as i64;
    if r.components == 1
        && r.non_manifold_edges.is_empty()
        && r.orientable
        && r.out_of_range.is_empty()
    {
        let twice = 2 - r.euler_characteristic - r.boundary_loops as i64;
        if twice >= 0 && twice % 2 == 0 {
            r.genus = Some((twice / 2) as u32);
        }
    }
    r
}

fn count_roots(sets: &mut DisjointSets, member: &[bool]) -> usize {
    (0..member.len() as u32).filter(|&v| member[v as usize] && sets.find(v) == v).count()
}

/// `(face, earlier face)` for faces over the same vertex set.
fn duplicates(mesh: &TriMesh, valid: &[bool]) -> Vec<(u32, u32)> {
    let mut keys: Vec<([u32; 3], u32)> = mesh
        .triangles
        .iter()
        .enumerate()
        .filter(|(f, _)| valid[*f])
        .map(|(f, t)| {
            let mut k = *t;
            k.sort_unstable();
            (k, f as u32)
        })
        .collect();
    keys.sort_unstable();
    let mut out = Vec::new();
    for w in keys.chunk_by(|a, b| a.0 == b.0) {
        out.extend(w[1..].iter().map(|&(_, f)| (f, w[0].1)));
    }
    out.sort_unstable();
    out
}

/// Vertices whose corners do not form one fan. Corners `3f + k` are linked
/// when two faces share an edge at that vertex.
fn non_manifold_vertices(mesh: &TriMesh, topo: &EdgeTopology, valid: &[bool]) -> Vec<u32> {
    let nf = mesh.triangles.len();
    let mut fans = DisjointSets::new(3 * nf);
    for e in 0..topo.edge_count() {
        let hes = topo.half_edges(e);
        let [lo, hi] = topo.edges[e];
        let corner = |he: u32, v: u32| {
            let f = he / 3;
            let k = mesh.triangles[f as usize].iter().position(|&x| x == v).unwrap_or(0);
            3 * f + k as u32
        };
        for w in hes.windows(2) {
            fans.union(corner(w[0], lo), corner(w[1], lo));
            fans.union(corner(w[0], hi), corner(w[1], hi));
        }
    }
    let nv = mesh.positions.len();
    let mut first = vec![u32::MAX; nv];
    let mut bad = vec![false; nv];
    for f in (0..nf).filter(|&f| valid[f]) {
        let t = mesh.triangles[f];
        for k in 0..3 {
            let v = t[k];
            if t[..k].contains(&v) {
                continue;
            }
            let k0 = t.iter().position(|&x| x == v).unwrap_or(k);
            let root = fans.find(3 * f as u32 + k0 as u32);
            let slot = &mut first[v as usize];
            if *slot == u32::MAX {
                *slot = root;
            } else if *slot != root {
                bad[v as usize] = true;
            }
        }
    }
    (0..nv as u32).filter(|&v| bad[v as usize]).collect()
}

/// Orientation of edge-connected patches (faces linked through edges with
/// exactly two faces), found by a depth-first walk.
pub(crate) struct Patches {
    /// Whether each face must be flipped to agree with its patch's seed face.
    pub flip: Vec<bool>,
    /// Patch id of each face (`NONE` for invalid faces).
    pub patch: Vec<u32>,
    /// Whether each patch can be oriented consistently.
    pub orientable: Vec<bool>,
}

pub(crate) fn orientation_parity(mesh: &TriMesh, topo: &EdgeTopology, valid: &[bool]) -> Patches {
    let nf = mesh.triangles.len();
    let mut flip = vec![false; nf];
    let mut patch = vec![crate::NONE; nf];
    let mut orientable = Vec::new();
    let mut stack = Vec::new();
    for seed in 0..nf {
        if patch[seed] != crate::NONE || !valid[seed] {
            continue;
        }
        let id = orientable.len() as u32;
        orientable.push(true);
        patch[seed] = id;
        stack.push(seed as u32);
        while let Some(f) = stack.pop() {
            for k in 0..3 {
                let e = topo.face_edges[f as usize][k];
                if e == crate::NONE {
                    continue;
                }
                let &[h0, h1] = topo.half_edges(e as usize) else { continue };
                let (mine, other) = if h0 / 3 == f { (h0, h1) } else { (h1, h0) };
                let g = other / 3;
                if g == f {
                    continue;
                }
                let same_dir =
                    EdgeTopology::is_forward(mesh, mine) == EdgeTopology::is_forward(mesh, other);
                let want = flip[f as usize] ^ same_dir;
                if patch[g as usize] != crate::NONE {
                    if flip[g as usize] != want {
                        orientable[id as usize] = false;
                    }
                } else {
                    patch[g as usize] = id;
                    flip[g as usize] = want;
                    stack.push(g);
                }
            }
        }
    }
    Patches { flip, patch, orientable }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zoo;

    /// Expected figures of one zoo mesh.
    struct Expect {
        boundary_edges: usize,
        loops: usize,
        non_manifold_edges: usize,
        non_manifold_vertices: usize,
        components: usize,
        watertight: bool,
        euler: i64,
        genus: Option<u32>,
        degenerate: usize,
        duplicates: usize,
    }

    fn check(name: &str, r: &ValidationReport, e: &Expect) {
        assert_eq!(r.boundary_edges.len(), e.boundary_edges, "{name}: boundary edges");
        assert_eq!(r.boundary_loops, e.loops, "{name}: loops");
        assert_eq!(r.non_manifold_edges.len(), e.non_manifold_edges, "{name}: nm edges");
        assert_eq!(r.non_manifold_vertices.len(), e.non_manifold_vertices, "{name}: nm vertices");
        assert_eq!(r.components, e.components, "{name}: components");
        assert_eq!(r.is_watertight(), e.watertight, "{name}: watertight");
        assert_eq!(r.euler_characteristic, e.euler, "{name}: euler");
        assert_eq!(r.genus, e.genus, "{name}: genus");
        assert_eq!(r.degenerate_faces.len(), e.degenerate, "{name}: degenerate");
        assert_eq!(r.duplicate_faces.len(), e.duplicates, "{name}: duplicates");
    }

    #[test]
    fn zoo_figures() {
        let closed = |euler, genus| Expect {
            boundary_edges: 0,
            loops: 0,
            non_manifold_edges: 0,
            non_manifold_vertices: 0,
            components: 1,
            watertight: true,
            euler,
            genus: Some(genus),
            degenerate: 0,
            duplicates: 0,
        };
        let cases: Vec<(&str, Expect)> = vec![
            ("tetrahedron", closed(2, 0)),
            ("cube", closed(2, 0)),
            ("torus", closed(0, 1)),
            (
                "open_disk",
                Expect { boundary_edges: 8, loops: 1, watertight: false, ..closed(1, 0) },
            ),
            ("fan", Expect { boundary_edges: 14, loops: 1, watertight: false, ..closed(1, 0) }),
            (
                "mobius",
                Expect {
                    boundary_edges: 10,
                    loops: 1,
                    watertight: false,
                    genus: None,
                    ..closed(0, 0)
                },
            ),
            (
                "hourglass",
                Expect {
                    boundary_edges: 0,
                    non_manifold_vertices: 1,
                    // Two tetrahedra sharing a vertex: V = 7, E = 12, F = 8.
                    euler: 3,
                    genus: None,
                    ..closed(3, 0)
                },
            ),
            (
                "book",
                Expect {
                    boundary_edges: 6,
                    loops: 1,
                    non_manifold_edges: 1,
                    watertight: false,
                    genus: None,
                    ..closed(1, 0)
                },
            ),
            ("zero_area", Expect { degenerate: 1, ..closed(2, 0) }),
            (
                "duplicated_vertices",
                Expect {
                    boundary_edges: 24,
                    loops: 6,
                    components: 6,
                    watertight: false,
                    genus: None,
                    ..closed(6, 0)
                },
            ),
            (
                "flipped_face",
                Expect {
                    // The flipped face makes all three of its edges inconsistent.
                    watertight: false,
                    ..closed(2, 0)
                },
            ),
            (
                "duplicate_face",
                Expect {
                    non_manifold_edges: 3,
                    watertight: false,
                    duplicates: 1,
                    genus: None,
                    euler: 3,
                    ..closed(3, 0)
                },
            ),
            ("two_components", Expect { components: 2, genus: None, euler: 4, ..closed(4, 0) }),
        ];
        let zoo: std::collections::HashMap<_, _> = zoo::all().into_iter().collect();
        assert_eq!(zoo.len(), cases.len(), "every zoo mesh has expected figures");
        for (name, e) in &cases {
            let r = validate(&zoo[name]);
            check(name, &r, e);
        }
    }

    #[test]
    fn flipped_face_reports_its_edges() {
        let r = validate(&zoo::flipped_face());
        assert_eq!(r.inconsistent_edges.len(), 3);
        assert!(r.orientable);
    }

    #[test]
    fn out_of_range_and_nan_are_reported() {
        let mut m = zoo::tetrahedron();
        m.triangles.push([0, 1, 9]);
        m.positions[2].x = f32::NAN;
        let r = validate(&m);
        assert_eq!(r.out_of_range, vec![(4, 2)]);
        assert_eq!(r.non_finite_vertices, vec![2]);
        assert!(!r.is_watertight());
        assert_eq!(r.genus, None);
    }

    #[test]
    fn empty_mesh_is_not_watertight() {
        let r = validate(&TriMesh::default());
        assert!(!r.is_watertight());
        assert_eq!(r.components, 0);
    }
}
