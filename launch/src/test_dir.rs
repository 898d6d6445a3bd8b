//! The unit tests' temporary directory: fresh and empty when made, removed when dropped.

use std::path::Path;

/// A directory under the system's temp dir, named after `tag` with a random suffix
/// (`tempfile`), owner-only.
pub(crate) struct TestDir(tempfile::TempDir);

impl TestDir {
    pub(crate) fn new(tag: &str) -> Self {
        Self(tempfile::Builder::new().prefix(&format!("bg-{tag}-")).tempdir().expect("test dir"))
    }
}

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}
