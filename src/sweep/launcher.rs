//! The local launcher: runs a sweep's jobs as child processes (`obslearn run-job`), at most N at
//! a time, and tells a `SweepDisplay` (the command layer's bars and lines) how they go.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use super::job::{JobNote, JobProgress, JobState, is_running, job_dir, job_state, mark_failed};
use super::reuse::{CopiedStages, adopt_twin};
use super::spec::{Job, Sweep};

#[derive(Debug, Default, Clone, PartialEq)]
pub struct Summary {
    pub done: usize,
    pub skipped: usize,
    /// Finished in another sweep of the runs folder with the same config, copied from there.
    pub copied: usize,
    /// Being run by another process (another launcher on the same runs folder): left to it.
    pub elsewhere: usize,
    pub failed: Vec<(usize, String)>,
    /// The signal (SIGINT, SIGTERM, SIGHUP) that stopped the sweep, if one did.
    pub stopped_by: Option<i32>,
    /// Jobs stopped part-way by it, each at its next update with a resume point saved.
    pub stopped: Vec<usize>,
    /// Jobs it left unstarted.
    pub not_started: usize,
}

/// The signal that asked the sweep to stop, 0 for none.
static STOP: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

#[cfg(unix)]
extern "C" fn on_stop(signal: libc::c_int) {
    STOP.store(signal, std::sync::atomic::Ordering::SeqCst);
    // A second one ends the sweep at once (its jobs with it).
    // SAFETY: signal() is async-signal-safe.
    unsafe {
        libc::signal(signal, libc::SIG_DFL);
    }
}

/// Makes SIGINT, SIGTERM and SIGHUP stop the sweep gracefully: no new job starts, and each
/// running one is asked to stop at its next update with a resume point saved.
/// A signal ignored when the sweep started (`nohup` ignores SIGHUP, a shell's `&` SIGINT)
/// stays ignored: the sweep goes on as it was asked to.
fn stop_gracefully_at_signals() {
    #[cfg(unix)]
    for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: sigaction with a null new action only reads the disposition; the handler
        // only stores into an atomic and resets its own disposition.
        unsafe {
            let mut old: libc::sigaction = std::mem::zeroed();
            if libc::sigaction(signal, std::ptr::null(), &mut old) == 0 && old.sa_sigaction == libc::SIG_IGN {
                continue;
            }
            libc::signal(signal, on_stop as *const () as libc::sighandler_t);
        }
    }
}

fn stop_requested() -> Option<i32> {
    match STOP.load(std::sync::atomic::Ordering::SeqCst) {
        0 => None,
        signal => Some(signal),
    }
}

/// Asks a job process to stop at its next update, saving a resume point (`job::stop_at_signals`).
fn ask_to_stop(child: &Child) {
    #[cfg(unix)]
    // SAFETY: kill() with a pid this process started and has not reaped.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
}

/// The conventional name of a signal.
pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        1 => "SIGHUP",
        2 => "SIGINT",
        3 => "SIGQUIT",
        6 => "SIGABRT",
        9 => "SIGKILL",
        10 => "SIGUSR1",
        11 => "SIGSEGV",
        15 => "SIGTERM",
        24 => "SIGXCPU",
        _ => "another signal",
    }
}

/// One argument of the command line that runs a job alone: a literal, or the job's index
/// (which a Slurm array task takes from its task id).
#[derive(Clone, Debug, PartialEq)]
pub enum JobArg {
    Literal(String),
    Index,
}

/// The command line that runs one job of `sweep` alone, its index left as `JobArg::Index`.
pub fn run_job_command(sweep: &Sweep, runs_dir: &Path) -> Vec<JobArg> {
    let literal = |s: &str| JobArg::Literal(s.to_owned());
    let mut args = vec![
        literal("run-job"),
        literal(&sweep.path.display().to_string()),
        literal("--index"),
        JobArg::Index,
        literal("--runs-dir"),
        literal(&runs_dir.display().to_string()),
    ];
    args.extend(sweep.selection_args().into_iter().map(JobArg::Literal));
    args
}

/// The command line that runs job `index` of `sweep` alone.
pub fn run_job_args(sweep: &Sweep, index: usize, runs_dir: &Path) -> Vec<String> {
    run_job_command(sweep, runs_dir)
        .into_iter()
        .map(|arg| match arg {
            JobArg::Literal(s) => s,
            JobArg::Index => index.to_string(),
        })
        .collect()
}

fn spawn(sweep: &Sweep, index: usize, runs_dir: &Path, log: &Path) -> Result<Child> {
    // On Linux /proc/self/exe is this very binary even after the file was rebuilt or deleted
    // (current_exe would then name a missing file), so every job runs the launcher's code.
    let exe = if cfg!(target_os = "linux") {
        PathBuf::from("/proc/self/exe")
    } else {
        std::env::current_exe().context("finding the obslearn executable")?
    };
    // A FAILED note left by an earlier run would be read as this run's reason.
    let _ = std::fs::remove_file(log.with_file_name("FAILED"));
    let stderr = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let mut command = Command::new(&exe);
    command
        .args(run_job_args(sweep, index, runs_dir))
        .arg("--progress-json")
        .stdout(Stdio::piped())
        .stderr(stderr);
    // Its own process group: a Ctrl-C at the terminal reaches the launcher alone, which asks
    // each job to stop with its resume point (a job killed by SIGINT would save none).
    #[cfg(unix)]
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    // A job dies with the launcher, so an interrupted sweep leaves no orphan writing results.
    // A launcher killed between the fork and the prctl sends no signal: the child checks that
    // its parent is still the launcher once the signal is armed.
    #[cfg(target_os = "linux")]
    unsafe {
        use std::os::unix::process::CommandExt;
        let launcher = libc::getpid();
        command.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if libc::getppid() != launcher {
                libc::_exit(3);
            }
            Ok(())
        });
    }
    command.spawn().with_context(|| {
        format!(
            "starting a job process ({}); run the sweep again: it resumes",
            exe.display()
        )
    })
}

/// `channels=LA memory=0 seed=1`.
pub fn labels_line(job: &Job) -> String {
    let labels: Vec<String> = job.labels.iter().map(|(k, v)| format!("{k}={v}")).collect();
    labels.join(" ")
}

/// The jobs a launch runs, once they are known.
pub struct Launch<'a> {
    pub sweep: &'a Sweep,
    /// Jobs to run here, and their training steps in all.
    pub to_run: usize,
    pub steps: u64,
    pub parallel: usize,
    pub skipped: usize,
    pub copied: usize,
}

/// How a running sweep is shown; the launcher calls it from its own thread and from one reader
/// thread per running job.
pub trait SweepDisplay: Sync {
    fn begin(&self, launch: &Launch);
    /// Job `job`'s process started.
    fn job_started(&self, job: &Job);
    /// A progress line of a running job.
    fn job_progress(&self, job: &Job, progress: &JobProgress);
    /// A job ended (done, failed or left to another process): its training steps count as
    /// finished. `line` says how it ended, `counts` how the sweep stands.
    fn job_ended(&self, job: &Job, line: String, counts: String);
    /// A line about one job or the sweep.
    fn say(&self, line: String);
    fn end(&self);
}

/// Runs every job of `sweep` not yet done, `parallel` at a time, shown on `display`.
pub fn run_sweep(
    sweep: &Sweep,
    runs_dir: &Path,
    parallel: usize,
    display: &dyn SweepDisplay,
) -> Result<Summary> {
    let mut summary = Summary::default();
    let mut queue = VecDeque::new();
    for job in &sweep.jobs {
        match job_state(&job_dir(runs_dir, sweep, job), job) {
            JobState::Done => summary.skipped += 1,
            JobState::Mismatch => summary.failed.push((
                job.index,
                format!(
                    "{} holds another config under this id",
                    job_dir(runs_dir, sweep, job).display()
                ),
            )),
            JobState::Pending if adopt_twin(runs_dir, sweep, job)?.is_some() => summary.copied += 1,
            _ => queue.push_back(job),
        }
    }
    display.begin(&Launch {
        sweep,
        to_run: queue.len(),
        steps: queue.iter().map(|j| j.config.total_steps()).sum(),
        parallel: parallel.max(1),
        skipped: summary.skipped,
        copied: summary.copied,
    });
    stop_gracefully_at_signals();
    // Each running job's progress lines are read on a thread of this scope.
    std::thread::scope(|scope| -> Result<()> {
        let mut running: Vec<(&Job, Child, PathBuf, Instant, std::thread::ScopedJoinHandle<()>)> = Vec::new();
        let mut pending = queue.len();
        loop {
            if let (Some(signal), None) = (stop_requested(), summary.stopped_by) {
                summary.stopped_by = Some(signal);
                summary.not_started = queue.len();
                pending -= queue.len();
                queue.clear();
                for (_, child, ..) in &running {
                    ask_to_stop(child);
                }
                display.say(format!(
                    "{}: stopping the {} running job(s) at their next update, each saving a resume point ({} again stops at once)",
                    signal_name(signal),
                    running.len(),
                    signal_name(signal)
                ));
            }
            while running.len() < parallel.max(1) && !queue.is_empty() {
                let job = queue.pop_front().expect("non-empty");
                let dir = job_dir(runs_dir, sweep, job);
                let log = dir.join("stderr.log");
                if is_running(&dir) {
                    pending -= 1;
                    summary.elsewhere += 1;
                    display.say(format!(
                        "job {} ({}): being run by another process; left to it",
                        job.index,
                        labels_line(job)
                    ));
                    continue;
                }
                // A job that cannot start (its folder not writable) fails alone; the others go on.
                let started = std::fs::create_dir_all(&dir)
                    .with_context(|| format!("creating {}", dir.display()))
                    .and_then(|()| spawn(sweep, job.index, runs_dir, &log));
                let mut child = match started {
                    Ok(child) => child,
                    Err(e) => {
                        pending -= 1;
                        let why = format!("{e:#}");
                        display.say(format!(
                            "job {} ({}): FAILED to start: {why}",
                            job.index,
                            labels_line(job)
                        ));
                        summary.failed.push((job.index, why));
                        continue;
                    }
                };
                let stdout = child.stdout.take().expect("piped stdout");
                display.job_started(job);
                let reader = scope.spawn(move || {
                    for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                        if let Ok(p) = serde_json::from_str::<JobProgress>(&line) {
                            display.job_progress(job, &p);
                        } else if let Ok(JobNote { note }) = serde_json::from_str(&line) {
                            display.say(format!("job {} ({}): {note}", job.index, labels_line(job)));
                        }
                    }
                });
                running.push((job, child, dir, Instant::now(), reader));
            }
            if running.is_empty() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(100));
            let mut still = Vec::new();
            for (job, mut child, dir, started, reader) in running {
                let status = match child.try_wait() {
                    Ok(Some(status)) => Ok(status),
                    Ok(None) => {
                        still.push((job, child, dir, started, reader));
                        continue;
                    }
                    // Its state cannot be read: stop it rather than leave it unwatched (and the
                    // scope waiting on its reader); it resumes at the next launch.
                    Err(e) => {
                        let _ = child.kill();
                        let _ = child.wait();
                        Err(e)
                    }
                };
                let _ = reader.join();
                pending -= 1;
                let wall = started.elapsed().as_secs_f64();
                let outcome = match status {
                    Err(e) => {
                        let why = format!("its state could not be read ({e}); it was stopped");
                        summary.failed.push((job.index, why.clone()));
                        format!("FAILED: {why}")
                    }
                    Ok(status) if status.success() => {
                        summary.done += 1;
                        let copied = CopiedStages::of(&dir).map_or(String::new(), |c| {
                            format!(
                                " (its first {} stage(s) copied from {})",
                                c.stages,
                                c.from.display()
                            )
                        });
                        format!("{} steps in {wall:.0} s{copied}", job.config.total_steps())
                    }
                    // Asked to stop by the launcher: resumable, not failed.
                    Ok(_) if summary.stopped_by.is_some() && dir.join(super::folder::STOPPED).is_file() => {
                        summary.stopped.push(job.index);
                        "stopped, with a resume point saved (the sweep resumes it)".to_owned()
                    }
                    // Another launcher took the job between our check and our start.
                    Ok(_) if is_running(&dir) => {
                        summary.elsewhere += 1;
                        "being run by another process; left to it".to_owned()
                    }
                    Ok(status) => {
                        let why = failure_reason(&dir, status);
                        if let Err(e) = mark_failed(&dir, &format!("{why}\n(full log in stderr.log)\n")) {
                            display.say(format!("could not write FAILED for job {}: {e:#}", job.index));
                        }
                        summary.failed.push((job.index, why.clone()));
                        format!("FAILED: {why}")
                    }
                };
                let counts = format!(
                    "{} done, {} failed, {pending} to go",
                    summary.done,
                    summary.failed.len()
                );
                display.job_ended(
                    job,
                    format!("job {} ({}): {outcome}", job.index, labels_line(job)),
                    counts,
                );
            }
            running = still;
        }
    })?;
    display.end();
    Ok(summary)
}

/// The last 64 KiB of a job's log, where its failure is (a job can log for days).
fn log_tail(path: &Path) -> String {
    use std::io::{Read, Seek, SeekFrom};
    const TAIL: u64 = 64 * 1024;
    let Ok(mut file) = std::fs::File::open(path) else {
        return String::new();
    };
    let length = file.metadata().map_or(0, |m| m.len());
    let mut bytes = Vec::new();
    if file.seek(SeekFrom::Start(length.saturating_sub(TAIL))).is_ok() {
        let _ = file.read_to_end(&mut bytes);
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Why a job process failed, in one line: its own note in `FAILED` (written by `run_job`, a
/// panic included), else the panic or last line of its log; then how it exited, naming the
/// signal that killed it.
fn failure_reason(dir: &Path, status: std::process::ExitStatus) -> String {
    let own = std::fs::read_to_string(dir.join("FAILED")).unwrap_or_default();
    let log = log_tail(&dir.join("stderr.log"));
    let lines: Vec<&str> = log.lines().filter(|l| !l.trim().is_empty()).collect();
    // A panic prints "thread '...' panicked at FILE:LINE:" and its message on the next line.
    let panic = lines.iter().position(|l| l.contains("panicked at")).map(|i| {
        let message = lines.get(i + 1).copied().unwrap_or("");
        format!("{} {message}", lines[i].trim())
    });
    let last = lines
        .iter()
        .rev()
        .find(|l| !l.starts_with("note: run with `RUST_BACKTRACE"))
        .map(|l| l.to_string());
    let message = own
        .lines()
        .next()
        .filter(|l| !l.trim().is_empty())
        .map(str::to_owned)
        .or(panic)
        .or(last);
    let exit = describe_exit(status);
    match message {
        Some(message) => format!("{message} ({exit})"),
        None if disk_full(dir) => format!(
            "it could write no message: the disk holding {} is full; free some space and run the sweep again, it resumes ({exit})",
            dir.display()
        ),
        None => format!("no message in {} ({exit})", dir.join("stderr.log").display()),
    }
}

/// Whether the file system holding `dir` has no space left for this user.
fn disk_full(dir: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let Ok(path) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
            return false;
        };
        let mut stats = std::mem::MaybeUninit::<libc::statvfs>::uninit();
        // SAFETY: a NUL-terminated path and a buffer statvfs fills on success.
        if unsafe { libc::statvfs(path.as_ptr(), stats.as_mut_ptr()) } == 0 {
            // SAFETY: filled by the successful call.
            return unsafe { stats.assume_init() }.f_bavail == 0;
        }
    }
    false
}

/// "exit status 1", or "killed by signal 9 (SIGKILL)".
fn describe_exit(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(signal) = status.signal() {
            return format!("killed by signal {signal} ({})", signal_name(signal));
        }
    }
    match status.code() {
        Some(code) => format!("exit status {code}"),
        None => "no exit status".into(),
    }
}
