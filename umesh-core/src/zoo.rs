//! The mesh zoo: tiny, nasty meshes that every mesh algorithm is tested on
//! (STYLE.md rule 19). Each is built by hand so its figures are known; the
//! expected validation figures are asserted in `validate.rs`'s tests.

use crate::TriMesh;
use glam::Vec3;

/// Every zoo mesh with its name.
#[must_use]
pub fn all() -> Vec<(&'static str, TriMesh)> {
    vec![
        ("tetrahedron", tetrahedron()),
        ("cube", cube()),
        ("torus", torus(8, 5)),
        ("open_disk", open_disk(8)),
        ("fan", fan(12)),
        ("mobius", mobius()),
        ("hourglass", hourglass()),
        ("book", book()),
        ("zero_area", zero_area()),
        ("duplicated_vertices", duplicated_vertices()),
        ("flipped_face", flipped_face()),
        ("duplicate_face", duplicate_face()),
        ("two_components", two_components()),
    ]
}

/// The zoo meshes that are closed, oriented 2-manifolds with no degenerate
/// faces: inputs every algorithm must handle exactly.
#[must_use]
pub fn closed_manifolds() -> Vec<(&'static str, TriMesh)> {
    vec![
        ("tetrahedron", tetrahedron()),
        ("cube", cube()),
        ("torus", torus(8, 5)),
        ("two_components", two_components()),
    ]
}

fn v(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

/// A tetrahedron with corners at the origin and the unit axes, outward.
#[must_use]
pub fn tetrahedron() -> TriMesh {
    TriMesh::new(
        vec![v(0., 0., 0.), v(1., 0., 0.), v(0., 1., 0.), v(0., 0., 1.)],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
}

/// The unit cube `[0, 1]³`, 12 outward triangles; vertex `x + 2y + 4z`.
#[must_use]
pub fn cube() -> TriMesh {
    let positions =
        (0..8).map(|i| v((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32)).collect();
    TriMesh::new(positions, CUBE_FACES.to_vec())
}

const CUBE_FACES: [[u32; 3]; 12] = [
    [0, 2, 3],
    [0, 3, 1],
    [4, 5, 7],
    [4, 7, 6],
    [0, 1, 5],
    [0, 5, 4],
    [2, 6, 7],
    [2, 7, 3],
    [0, 4, 6],
    [0, 6, 2],
    [1, 3, 7],
    [1, 7, 5],
];

/// A torus with `major × minor` quads split into triangles (genus 1).
///
/// # Panics
/// When `major` or `minor` is below 3.
#[must_use]
pub fn torus(major: u32, minor: u32) -> TriMesh {
    assert!(major >= 3 && minor >= 3);
    let mut positions = Vec::new();
    for i in 0..major {
        let a = i as f32 / major as f32 * std::f32::consts::TAU;
        for j in 0..minor {
            let b = j as f32 / minor as f32 * std::f32::consts::TAU;
            let r = 1.0 + 0.4 * b.cos();
            positions.push(v(r * a.cos(), 0.4 * b.sin(), r * a.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % major) * minor + (j % minor);
    let mut triangles = Vec::new();
    for i in 0..major {
        for j in 0..minor {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// A flat disk in the xz-plane: a centre and `n` rim vertices, facing +y.
#[must_use]
pub fn open_disk(n: u32) -> TriMesh {
    let mut positions = vec![Vec3::ZERO];
    for i in 0..n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        positions.push(v(a.cos(), 0.0, a.sin()));
    }
    let triangles = (0..n).map(|i| [0, 1 + (i + 1) % n, 1 + i]).collect();
    TriMesh::new(positions, triangles)
}

/// An open fan of `n` thin triangles around a hub, spanning 30° in total.
#[must_use]
pub fn fan(n: u32) -> TriMesh {
    let mut positions = vec![Vec3::ZERO];
    for i in 0..=n {
        let a = i as f32 / n as f32 * 30f32.to_radians();
        positions.push(v(a.cos(), 0.0, a.sin()));
    }
    let triangles = (0..n).map(|i| [0, 2 + i, 1 + i]).collect();
    TriMesh::new(positions, triangles)
}

/// A Möbius strip of 5 quads (10 triangles): one boundary loop, not orientable.
#[must_use]
pub fn mobius() -> TriMesh {
    let n = 5u32;
    let mut positions = Vec::new();
    for i in 0..n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        let t = a / 2.0;
        for s in [-0.3f32, 0.3] {
            let r = 1.0 + s * t.cos();
            positions.push(v(r * a.cos(), s * t.sin(), r * a.sin()));
        }
    }
    let mut triangles = Vec::new();
    for i in 0..n {
        let (a, b) = (2 * i, 2 * i + 1);
        // The last column joins the first with its two rows swapped.
        let (c, d) = if i + 1 < n { (2 * i + 2, 2 * i + 3) } else { (1, 0) };
        triangles.push([a, c, b]);
        triangles.push([b, c, d]);
    }
    TriMesh::new(positions, triangles)
}

/// Two tetrahedra touching at one vertex: a non-manifold vertex, closed edges.
#[must_use]
pub fn hourglass() -> TriMesh {
    let mut m = tetrahedron();
    // Mirror the tetrahedron through the origin, sharing vertex 0.
    m.positions.extend([v(-1., 0., 0.), v(0., -1., 0.), v(0., 0., -1.)]);
    // A point reflection reverses handedness, so the windings are reversed too.
    m.triangles.extend([[0, 4, 5], [0, 6, 4], [0, 5, 6], [4, 6, 5]]);
    m
}

/// Three triangles sharing one edge: a non-manifold edge.
#[must_use]
pub fn book() -> TriMesh {
    TriMesh::new(
        vec![v(0., 0., 0.), v(0., 1., 0.), v(1., 0., 0.), v(0., 0., 1.), v(-1., 0., -1.)],
        vec![[0, 1, 2], [0, 1, 3], [1, 0, 4]],
    )
}

/// A closed tetrahedron where one edge carries a T-junction filled by a
/// zero-area triangle (its three corners are collinear).
#[must_use]
pub fn zero_area() -> TriMesh {
    let mut m = tetrahedron();
    m.positions.push(v(0.5, 0., 0.));
    // Face [0, 1, 3] is split at the midpoint 4 of edge 0–1; the sliver
    // [0, 1, 4] closes the gap against face [0, 2, 1].
    m.triangles = vec![[0, 2, 1], [0, 4, 3], [4, 1, 3], [0, 3, 2], [1, 2, 3], [0, 1, 4]];
    m
}

/// The unit cube with four vertices of its own per side (24 vertices), as
/// exporters write it for flat normals: six open squares until welded.
#[must_use]
pub fn duplicated_vertices() -> TriMesh {
    let cube = cube();
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for side in CUBE_FACES.chunks(2) {
        let base = positions.len() as u32;
        let mut local: Vec<u32> = Vec::new();
        for t in side {
            let mut out = [0; 3];
            for (k, &i) in t.iter().enumerate() {
                let slot = local.iter().position(|&x| x == i).unwrap_or_else(|| {
                    local.push(i);
                    positions.push(cube.positions[i as usize]);
                    local.len() - 1
                });
                out[k] = base + slot as u32;
            }
            triangles.push(out);
        }
    }
    TriMesh::new(positions, triangles)
}

/// A tetrahedron with one face wound the wrong way.
#[must_use]
pub fn flipped_face() -> TriMesh {
    let mut m = tetrahedron();
    m.triangles[3].swap(1, 2);
    m
}

/// A tetrahedron with one face stored twice, the second copy reversed.
#[must_use]
pub fn duplicate_face() -> TriMesh {
    let mut m = tetrahedron();
    let [a, b, c] = m.triangles[0];
    m.triangles.push([a, c, b]);
    m
}

/// Two disjoint tetrahedra.
#[must_use]
pub fn two_components() -> TriMesh {
    let mut m = tetrahedron();
    let other = tetrahedron();
    m.positions.extend(other.positions.iter().map(|p| *p + Vec3::splat(3.0)));
    m.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + 4)));
    m
}
