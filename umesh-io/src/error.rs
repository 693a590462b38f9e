//! The error type of umesh-io: every failure names the file, where in it
//! (line, byte offset or element) and what is wrong.

use std::fmt;
use std::path::PathBuf;

/// Where in a file an error was found.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Location {
    /// Nowhere in particular (the file as a whole).
    File,
    /// A 1-based line of a text file.
    Line(u64),
    /// A 0-based byte offset into the (decompressed) file.
    Byte(u64),
    /// A named element, such as `mesh 2, primitive 0`.
    Element(String),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File => Ok(()),
            Location::Line(n) => write!(f, ":{n}"),
            Location::Byte(n) => write!(f, ": at byte {n}"),
            Location::Element(e) => write!(f, ": {e}"),
        }
    }
}

/// Everything that can go wrong reading or writing a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused a read or a write.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said (kept out of `source()` so that error chains do
        /// not print it twice).
        cause: std::io::Error,
    },
    /// The file's contents are malformed.
    #[error("{}{location}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where in the file.
        location: Location,
        /// What is wrong.
        message: String,
    },
    /// The file is in a format, or uses a feature, that umesh does not read.
    #[error("{}: {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        message: String,
    },
    /// An output file exists and overwriting was not allowed.
    #[error("{}: already exists", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// Data to be written cannot be represented in the file (a file umesh
    /// could not read back is never written).
    #[error("{}: refusing to write {what}", path.display())]
    Unwritable {
        /// The file.
        path: PathBuf,
        /// What is wrong with the data.
        what: String,
    },
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), cause: source }
    }

    pub(crate) fn malformed(
        path: impl Into<PathBuf>,
        location: Location,
        message: impl Into<String>,
    ) -> Self {
        Error::Malformed { path: path.into(), location, message: message.into() }
    }
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
