//! umesh-io: every file umesh reads or writes, and the only crate that
//! touches the file system.
//!
//! Meshes come in as OBJ (our reader, see `obj.rs`), PLY (ASCII and binary, faces and
//! triangle strips) and glTF 2.0 (`.gltf`, `.glb`), each optionally
//! gzip-compressed; they go out as OBJ, binary PLY and GLB. The format is
//! taken from the content (gzip, PLY and GLB magic numbers, a JSON object)
//! and otherwise from the file extension. Micro-meshes are glTF with NVIDIA's
//! micromap extensions plus a `.bary` ([`bary`], [`read_micromesh`],
//! [`write_micromesh`]); environment maps (EXR, Radiance HDR) come in and
//! sRGB PNGs go out.
//!
//! Key decisions: a malformed file is an [`Error`] naming the file, the line
//! or byte offset and what is wrong, never a panic and never a silently
//! shortened mesh; outputs are written to a temporary file beside the target
//! and renamed into place, so a failed write leaves nothing half-written.
//!
//! # Example
//!
//! ```
//! let dir = std::env::temp_dir().join(format!("umesh-io-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("cube.ply");
//! let cube = umesh_core::zoo::cube();
//! umesh_io::write_mesh(&path, &cube, umesh_io::Overwrite::Yes).unwrap();
//! let loaded = umesh_io::read_mesh(&path).unwrap();
//! assert_eq!(loaded.mesh, cube);
//! assert_eq!(loaded.format, umesh_io::Format::Ply);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

pub mod bary;
mod error;
mod gltf_io;
mod image;
mod micromesh;
mod obj;
mod ply;

pub use bary::BaryValues;
pub use error::{Error, Location, Result};
pub use image::{EnvironmentMap, read_environment, srgb8, write_png};
pub use micromesh::{
    MicromeshOptions, Written, micromesh_files, read_micromesh, read_micromesh_with,
    write_micromesh,
};

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use umesh_core::TriMesh;

/// A mesh file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Format {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY.
    Ply,
    /// glTF 2.0 JSON (`.gltf`).
    Gltf,
    /// Binary glTF 2.0 (`.glb`).
    Glb,
}

impl Format {
    /// The format named by a file extension (`obj`, `ply`, `gltf`, `glb`),
    /// case-insensitively.
    #[must_use]
    pub fn from_extension(ext: &str) -> Option<Self> {
        match ext.to_ascii_lowercase().as_str() {
            "obj" => Some(Format::Obj),
            "ply" => Some(Format::Ply),
            "gltf" => Some(Format::Gltf),
            "glb" => Some(Format::Glb),
            _ => None,
        }
    }

    /// The format of a path, looking through a `.gz` suffix.
    #[must_use]
    pub fn from_path(path: &Path) -> Option<Self> {
        let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
        let name = name.strip_suffix(".gz").unwrap_or(&name);
        Format::from_extension(Path::new(name).extension()?.to_str()?)
    }

    /// A short name for reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Format::Obj => "obj",
            Format::Ply => "ply",
            Format::Gltf => "gltf",
            Format::Glb => "glb",
        }
    }
}

/// A mesh read from a file, with what the file said about itself.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedMesh {
    /// The triangles and positions, unwelded (as stored in the file).
    pub mesh: TriMesh,
    /// The format that was read.
    pub format: Format,
    /// Whether the file was gzip-compressed.
    pub gzipped: bool,
    /// Vertices stored in the file (OBJ `v` lines, PLY `vertex` count, glTF
    /// POSITION counts of the primitives read).
    pub file_vertices: usize,
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Reads a mesh file; the format is sniffed from the content, then the
/// extension.
///
/// # Errors
/// When the file cannot be read or is malformed.
pub fn read_mesh(path: impl AsRef<Path>) -> Result<LoadedMesh> {
    read_mesh_with(path, &ReadOptions::default())
}

/// Options of the readers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Follow glTF buffer and micromap URIs that leave the glTF's folder
    /// (absolute paths, or `..` above it). Off by default: a file from
    /// elsewhere must not make umesh read `/etc/passwd` as vertex data.
    pub allow_outside_uris: bool,
}

/// [`read_mesh`] with options.
///
/// # Errors
/// As [`read_mesh`].
pub fn read_mesh_with(path: impl AsRef<Path>, options: &ReadOptions) -> Result<LoadedMesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    read_mesh_bytes_with(&bytes, path, options)
}

/// The UTF-8 byte-order mark some editors put before text.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Reads a mesh from bytes in memory; `path` names it in errors, gives the
/// extension fallback and locates external glTF buffers.
///
/// # Errors
/// When the bytes are malformed.
pub fn read_mesh_bytes(bytes: &[u8], path: &Path) -> Result<LoadedMesh> {
    read_mesh_bytes_with(bytes, path, &ReadOptions::default())
}

/// [`read_mesh_bytes`] with options.
///
/// # Errors
/// As [`read_mesh_bytes`].
pub fn read_mesh_bytes_with(
    bytes: &[u8],
    path: &Path,
    options: &ReadOptions,
) -> Result<LoadedMesh> {
    let (data, gzipped): (std::borrow::Cow<[u8]>, bool) = if bytes.starts_with(&GZIP_MAGIC) {
        let mut out = Vec::new();
        flate2::read::MultiGzDecoder::new(bytes).read_to_end(&mut out).map_err(|e| {
            Error::malformed(
                path,
                Location::File,
                format!("gzip data is corrupt or truncated: {e}"),
            )
        })?;
        (out.into(), true)
    } else {
        (bytes.into(), false)
    };
    // A leading byte-order mark is not part of any text format's syntax.
    let data: &[u8] = data.strip_prefix(BOM).unwrap_or(&data);
    let format =
        sniff(data).or_else(|| Format::from_path(path)).ok_or_else(|| Error::Unsupported {
            path: path.to_path_buf(),
            message: "unknown mesh format (expected .obj, .ply, .gltf or .glb, optionally .gz)"
                .into(),
        })?;
    let (mesh, file_vertices) = match format {
        Format::Obj => obj::read(data, path)?,
        Format::Ply => ply::read(data, path)?,
        Format::Gltf | Format::Glb => gltf_io::read(data, path, options)?,
    };
    Ok(LoadedMesh { mesh, format, gzipped, file_vertices })
}

fn sniff(data: &[u8]) -> Option<Format> {
    if data.starts_with(b"ply\n") || data.starts_with(b"ply\r\n") {
        return Some(Format::Ply);
    }
    if data.starts_with(b"glTF") {
        return Some(Format::Glb);
    }
    let first = data.iter().find(|b| !b.is_ascii_whitespace())?;
    (*first == b'{').then_some(Format::Gltf)
}

/// Whether an existing output may be replaced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overwrite {
    /// Replace an existing file.
    Yes,
    /// Fail with [`Error::Exists`] when the file exists.
    No,
}

/// Writes `mesh` in the format of `path`'s extension (`.obj`, `.ply`, `.glb`).
///
/// # Errors
/// When the extension names no writable format, the file exists and
/// `overwrite` is [`Overwrite::No`], or the write fails (nothing is left
/// behind then).
pub fn write_mesh(path: impl AsRef<Path>, mesh: &TriMesh, overwrite: Overwrite) -> Result<()> {
    let path = path.as_ref();
    match Format::from_path(path) {
        Some(Format::Obj) => write_atomic(path, overwrite, |w| obj::write(mesh, w)),
        Some(Format::Ply) => write_atomic(path, overwrite, |w| ply::write(mesh, w)),
        Some(Format::Glb) => write_atomic(path, overwrite, |w| gltf_io::write_glb(mesh, w)),
        _ => Err(Error::Unsupported {
            path: path.to_path_buf(),
            message: "cannot write this format (use .obj, .ply or .glb)".into(),
        }),
    }
}

/// Writes a file through a temporary name in the same folder, then renames
/// it into place; on any failure the temporary file is removed.
///
/// # Errors
/// When the file exists and `overwrite` is [`Overwrite::No`], or on I/O failure.
pub fn write_atomic(
    path: &Path,
    overwrite: Overwrite,
    body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    if overwrite == Overwrite::No && path.exists() {
        return Err(Error::Exists { path: path.to_path_buf() });
    }
    let tmp = temporary_name(path);
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        body(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

fn temporary_name(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}
