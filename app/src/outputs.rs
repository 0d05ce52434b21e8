//! Output files of the subcommands: the folders they go in are made on the way.

use std::path::Path;

use anyhow::Context;

/// Creates the parent directory of `path` when it has one.
pub fn ensure_parent(path: &Path) -> anyhow::Result<()> {
    if let Some(p) = path.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("cannot create {}", p.display()))?;
    }
    Ok(())
}
