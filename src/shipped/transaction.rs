//! Publishing as a transaction: a sweep's shipped tables and manifest change together or not
//! at all, and one publish at a time.
//!
//! A publish holds the lock `DIR/.<sweep>.lock` from reading the shipped results to the end.
//! It writes the new files into `DIR/.<sweep>.staging/` (each synced), then renames that folder
//! to `DIR/.<sweep>.commit/`: that rename is the commit point. Then it moves each file into
//! place, the manifest last, and removes the folder. A publish killed before the commit point
//! leaves the previous results (its staging folder is removed by the next publish or read); one
//! killed after it is finished by the next publish or read (`recover`). The manifest names each
//! table with its SHA-256, so a table changed by anything else is refused when read.

use std::fs::{self, File};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use sha2::{Digest, Sha256};

/// `OBSLEARN_TEST_FAILPOINT=publish-kill:N` aborts the process at step N of a publish (as a
/// SIGKILL would stop it), `publish-error:N` fails that step as a full disk would: the tests'
/// way to stop a publish at every step. Unset, nothing happens.
const FAILPOINT_VARIABLE: &str = "OBSLEARN_TEST_FAILPOINT";

/// The step counter of one publish, for the failpoints.
struct Steps(usize);

impl Steps {
    fn next(&mut self) -> Result<()> {
        let step = self.0;
        self.0 += 1;
        match std::env::var(FAILPOINT_VARIABLE)
            .ok()
            .as_deref()
            .and_then(|v| v.split_once(':'))
        {
            Some(("publish-kill", n)) if n.parse() == Ok(step) => std::process::abort(),
            Some(("publish-error", n)) if n.parse() == Ok(step) => {
                Err(anyhow!("{}", std::io::Error::from_raw_os_error(libc::ENOSPC)))
                    .with_context(|| format!("step {step} of the publish ({FAILPOINT_VARIABLE})"))
            }
            _ => Ok(()),
        }
    }
}

/// The SHA-256 of `bytes`, in hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The SHA-256 of the file at `path`, in hex.
pub fn sha256_of_file(path: &Path) -> Result<String> {
    Ok(sha256_hex(
        &fs::read(path).with_context(|| format!("reading {}", path.display()))?,
    ))
}

/// The lock, staging and commit paths of `sweep`'s results in `dir`.
struct Places {
    lock: PathBuf,
    staging: PathBuf,
    commit: PathBuf,
}

impl Places {
    fn new(dir: &Path, sweep: &str) -> Self {
        Self {
            lock: dir.join(format!(".{sweep}.lock")),
            staging: dir.join(format!(".{sweep}.staging")),
            commit: dir.join(format!(".{sweep}.commit")),
        }
    }
}

/// The exclusive lock on one sweep's shipped results, held while it lives.
pub struct PublishLock {
    _file: File,
}

/// Takes the lock on `sweep`'s results in `dir` (created if need be), waiting for a publish
/// that holds it (and saying so through `waiting`).
pub fn lock(dir: &Path, sweep: &str, waiting: impl FnOnce(&Path)) -> Result<PublishLock> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = Places::new(dir, sweep).lock;
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening the lock {}", path.display()))?;
    if file.try_lock().is_err() {
        waiting(&path);
        file.lock()
            .with_context(|| format!("waiting for the lock {}", path.display()))?;
    }
    Ok(PublishLock { _file: file })
}

/// A shared lock on `sweep`'s results in `dir`, for a reader: it waits for a publish under way
/// and keeps one from starting while it reads. `None` where no lock can be taken (no such
/// folder, a read-only checkout): the reader then relies on the tables' hashes alone.
pub fn lock_shared(dir: &Path, sweep: &str) -> Option<PublishLock> {
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(Places::new(dir, sweep).lock)
        .ok()?;
    file.lock_shared().ok()?;
    Some(PublishLock { _file: file })
}

/// Finishes a publish of `sweep` into `dir` that was stopped after its commit point, and
/// removes one stopped before it; returns whether there was one. Call it holding the lock.
pub fn recover(dir: &Path, sweep: &str, _lock: &PublishLock) -> Result<bool> {
    let places = Places::new(dir, sweep);
    let mut found = false;
    if places.staging.exists() {
        fs::remove_dir_all(&places.staging)
            .with_context(|| format!("removing an unfinished publish, {}", places.staging.display()))?;
        found = true;
    }
    if places.commit.exists() {
        move_into_place(&places.commit, dir, &mut Steps(usize::MAX / 2))?;
        found = true;
    }
    Ok(found)
}

/// One file of a publish: its name in the results folder and its bytes.
pub struct NewFile {
    pub name: String,
    pub bytes: Vec<u8>,
}

/// Replaces `files` in `dir` as one: the manifest must come last in `files`. Call it holding
/// the lock, after `recover`.
pub fn commit(dir: &Path, sweep: &str, files: &[NewFile], _lock: &PublishLock) -> Result<()> {
    let places = Places::new(dir, sweep);
    let mut steps = Steps(0);
    fs::create_dir_all(&places.staging).with_context(|| format!("creating {}", places.staging.display()))?;
    for file in files {
        steps.next()?;
        let path = places.staging.join(&file.name);
        let mut out = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        std::io::Write::write_all(&mut out, &file.bytes)
            .with_context(|| format!("writing {}", path.display()))?;
        out.sync_all()
            .with_context(|| format!("syncing {}", path.display()))?;
    }
    sync_dir(&places.staging)?;
    steps.next()?;
    // The commit point: from here the new results are the published ones.
    fs::rename(&places.staging, &places.commit).with_context(|| {
        format!(
            "renaming {} to {}",
            places.staging.display(),
            places.commit.display()
        )
    })?;
    sync_dir(dir)?;
    move_into_place(&places.commit, dir, &mut steps)
}

/// Moves every file of the committed folder `commit` into `dir`, the manifest last, then
/// removes the folder.
fn move_into_place(commit: &Path, dir: &Path, steps: &mut Steps) -> Result<()> {
    let mut names: Vec<String> = fs::read_dir(commit)
        .with_context(|| format!("reading {}", commit.display()))?
        .map(|e| Ok(e?.file_name().to_string_lossy().into_owned()))
        .collect::<std::io::Result<_>>()
        .with_context(|| format!("reading {}", commit.display()))?;
    // Tables before the manifest, so that a reader never meets a manifest newer than them.
    names.sort_by_key(|name| (name.ends_with(".manifest.json"), name.clone()));
    for name in names {
        steps.next()?;
        fs::rename(commit.join(&name), dir.join(&name))
            .with_context(|| format!("moving {} into {}", name, dir.display()))?;
    }
    sync_dir(dir)?;
    steps.next()?;
    fs::remove_dir(commit).with_context(|| format!("removing {}", commit.display()))?;
    sync_dir(dir)
}

/// Makes the renames in `dir` durable (Linux syncs a folder's entries this way).
fn sync_dir(dir: &Path) -> Result<()> {
    let _ = File::open(dir).and_then(|d| d.sync_all());
    Ok(())
}

/// Whether a publish of `sweep` into `dir` was stopped part-way (`recover` finishes it).
pub fn interrupted(dir: &Path, sweep: &str) -> bool {
    let places = Places::new(dir, sweep);
    places.staging.exists() || places.commit.exists()
}

/// Refuses the bytes of `table` if their SHA-256 is not `expected`, naming the table and its
/// manifest.
pub fn verify_table(table: &Path, bytes: &[u8], expected: &str, manifest: &Path) -> Result<()> {
    let actual = sha256_hex(bytes);
    if actual != expected {
        bail!(
            "{} does not match its manifest {} (SHA-256 {actual}, the manifest says {expected}): the table was changed after it was published; restore it (`git checkout -- {}`) or publish again",
            table.display(),
            manifest.display(),
            table.display()
        );
    }
    Ok(())
}
