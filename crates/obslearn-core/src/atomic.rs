//! Files and folders replaced whole or not at all, so that a crash or a kill never leaves a
//! half-written result under its final name. Plain std and tempfile: the results store, the
//! checkpoints and the resume points all write through here.

use std::fs::File;
use std::path::Path;

use anyhow::{Context, Result, anyhow};

/// Writes `path` whole or not at all: `write` fills a temporary file of a unique name beside
/// it (two writers of one path never share one), which is synced and renamed over `path`, and
/// the folder is synced so the rename survives a crash.
pub fn replace_file(path: &Path, write: impl FnOnce(&mut File) -> Result<()>) -> Result<()> {
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".obslearn-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    write(tmp.as_file_mut()).with_context(|| format!("writing {}", path.display()))?;
    // The temporary file is private (0600); the result is for everyone who reads the folder.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path)
        .map_err(|e| anyhow!("renaming into {}: {}", path.display(), e.error))?;
    // Syncing a folder is how Linux makes a rename durable; elsewhere it may be refused.
    let _ = File::open(dir).and_then(|d| d.sync_all());
    Ok(())
}

/// Moves the finished folder `tmp` to `dir`, replacing what was there. The old folder is moved
/// aside first and removed only once the new one is in place, so a crash at any point leaves
/// the old or the new folder (the old one perhaps under `DIR.old`), never neither.
pub fn replace_dir(tmp: &Path, dir: &Path) -> Result<()> {
    let old = dir.with_extension("old");
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    if dir.exists() {
        std::fs::rename(dir, &old).with_context(|| format!("moving {} aside", dir.display()))?;
    }
    std::fs::rename(tmp, dir).with_context(|| format!("moving {} into {}", tmp.display(), dir.display()))?;
    if let Some(parent) = dir.parent() {
        let _ = File::open(parent).and_then(|d| d.sync_all());
    }
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    Ok(())
}
