//! What the binary's test files share: the binary and scratch folders.

use std::ffi::OsStr;
use std::ops::Deref;
use std::path::Path;
use std::process::Command;

/// The `umesh` binary that Cargo built for these tests.
pub fn umesh() -> Command {
    Command::new(env!("CARGO_BIN_EXE_umesh"))
}

/// A fresh folder under the system's temporary folder for one test,
/// removed with everything in it when the value is dropped, also when the
/// test fails (tests run in parallel in one process, so each has its own).
pub struct Scratch(tempfile::TempDir);

impl Scratch {
    /// A new empty folder whose name starts with `umesh-{tag}-`.
    pub fn new(tag: &str) -> Scratch {
        let dir = tempfile::Builder::new()
            .prefix(&format!("umesh-{tag}-"))
            .tempdir()
            .unwrap_or_else(|e| panic!("cannot create a scratch folder for {tag}: {e}"));
        Scratch(dir)
    }
}

impl Deref for Scratch {
    type Target = Path;

    fn deref(&self) -> &Path {
        self.0.path()
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        self.0.path()
    }
}

impl AsRef<OsStr> for Scratch {
    fn as_ref(&self) -> &OsStr {
        self.0.path().as_os_str()
    }
}
