//! Run-directory files: JSON read with the path in its errors, and files written whole (a
//! temporary beside them, then a rename), so a reader never sees half of one; CSV logs opened
//! to append or anew.

use anyhow::{Context, Result};
use serde::Deserialize;
use std::path::Path;

/// Write `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// A CSV log opened for writing: appended to where `append` (its header is there already),
/// otherwise made anew with `header` as its first line.
pub fn open_csv(path: &Path, header: &str, append: bool) -> Result<std::fs::File> {
    let mut csv = std::fs::OpenOptions::new()
        .create(true)
        .append(append)
        .write(true)
        .truncate(!append)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    if !append {
        use std::io::Write;
        writeln!(csv, "{header}")?;
    }
    Ok(csv)
}

/// Read a JSON file.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", path.display()))
}
