//! The base mesh: QEM decimation with meshoptimizer (Garland & Heckbert
//! 1997; Kapoulkine's meshoptimizer simplifier) to 1/ratio of the faces,
//! with its `Regularize` option (more even triangles, which suits micro-mesh
//! base meshes) and `LockBorder` (the input's boundaries are kept), then
//! checked and, where meshopt left them, non-manifold edges and vertices
//! repaired.

use crate::BakeError;
use umesh_core::{CleanupParams, TriMesh, cleanup, make_manifold, validate};

/// What decimation achieved.
#[derive(Clone, Debug, PartialEq)]
pub struct DecimateReport {
    /// Faces asked for.
    pub target_faces: usize,
    /// Faces of the base mesh.
    pub faces: usize,
    /// Vertices of the base mesh.
    pub vertices: usize,
    /// meshopt's error, relative to the mesh extent.
    pub relative_error: f32,
    /// Faces dropped to repair non-manifold edges.
    pub non_manifold_faces_dropped: usize,
    /// Vertex copies added to repair non-manifold vertices.
    pub vertices_split: usize,
}

/// Decimates `mesh` (welded and cleaned) to about `faces / ratio` faces.
///
/// # Errors
/// When `ratio < 1` or the result has no faces.
pub fn decimate(mesh: &TriMesh, ratio: f32) -> Result<(TriMesh, DecimateReport), BakeError> {
    if ratio.is_nan() || ratio < 1.0 {
        return Err(BakeError::Parameter(format!("--ratio must be ≥ 1, got {ratio}")));
    }
    let target_faces = ((mesh.face_count() as f32 / ratio).round() as usize).max(4);
    let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let bytes: &[u8] = bytemuck::cast_slice(&mesh.positions);
    let adapter = meshopt::VertexDataAdapter::new(bytes, 12, 0)
        .map_err(|e| BakeError::Parameter(format!("vertex data: {e:?}")))?;
    use meshopt::SimplifyOptions as O;
    // meshopt can leave a few non-manifold edges (crates.md measured 3 at
    // 1M → 15.7k); a slightly different target count or regularization
    // usually avoids them, and that is better than cutting holes to repair.
    let attempts = [
        (O::Regularize | O::LockBorder, 1.0f32),
        (O::Regularize | O::LockBorder, 1.03),
        (O::Regularize | O::LockBorder, 0.97),
        (O::RegularizeLight | O::LockBorder, 1.0),
        (O::LockBorder, 1.0),
    ];
    let mut best: Option<(TriMesh, f32, usize)> = None;
    for (options, factor) in attempts {
        let target = ((target_faces as f32 * factor) as usize).max(4);
        let mut error = 0.0f32;
        let out = meshopt::simplify(&indices, &adapter, 3 * target, 1.0, options, Some(&mut error));
        let mut base = TriMesh::new(
            mesh.positions.clone(),
            out.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        );
        cleanup(&mut base, &CleanupParams::default());
        let bad = validate(&base).non_manifold_edges.len();
        if best.as_ref().is_none_or(|b| bad < b.2) {
            best = Some((base, error, bad));
        }
        if bad == 0 {
            break;
        }
    }
    let (mut base, error, _) = best.ok_or(BakeError::EmptyBase)?;
    let (dropped, split) = make_manifold(&mut base);
    // No welding now: it would merge the copies of split vertices again.
    cleanup(&mut base, &CleanupParams { weld: false, ..CleanupParams::default() });
    if base.face_count() == 0 {
        return Err(BakeError::EmptyBase);
    }
    let report = validate(&base);
    if !report.is_manifold() {
        return Err(BakeError::Parameter(
            "decimation left a non-manifold base mesh after repair".into(),
        ));
    }
    let r = DecimateReport {
        target_faces,
        faces: base.face_count(),
        vertices: base.vertex_count(),
        relative_error: error,
        non_manifold_faces_dropped: dropped,
        vertices_split: split,
    };
    Ok((base, r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::sample;

    #[test]
    fn decimates_closed_meshes_to_closed_manifolds() {
        let mesh = sample::noisy_sphere(24, 3);
        let (base, r) = decimate(&mesh, 32.0).unwrap();
        assert!(
            base.face_count() <= 2 * r.target_faces && base.face_count() >= r.target_faces / 2,
            "{r:?}"
        );
        let v = validate(&base);
        assert!(v.is_watertight() && v.is_manifold() && v.genus == Some(0), "{v:?}");
    }

    #[test]
    fn keeps_boundaries_of_open_meshes() {
        // A sphere with a cap removed has one boundary loop.
        let mut mesh = sample::icosphere(20);
        mesh.triangles.retain(|t| t.iter().any(|&i| mesh.positions[i as usize].y < 0.8));
        let before = validate(&mesh);
        let (base, _) = decimate(&mesh, 16.0).unwrap();
        let after = validate(&base);
        assert_eq!(after.boundary_loops, before.boundary_loops);
        assert!(after.is_manifold());
        assert!(decimate(&mesh, 0.5).is_err());
    }
}
