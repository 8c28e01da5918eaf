//! The local launcher: runs a sweep's jobs as child processes (`obslearn run-job`), at most N at
//! a time, with one progress bar per running job and one for the whole sweep.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::job::{JobProgress, JobState, adopt_twin, is_running, job_dir, job_state, mark_failed};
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
}

/// The command line that runs job `index` of `sweep` alone (also what a Slurm array task runs).
pub fn run_job_args(sweep: &Sweep, index: usize, runs_dir: &Path) -> Vec<String> {
    let mut args = vec![
        "run-job".to_owned(),
        sweep.path.display().to_string(),
        "--index".to_owned(),
        index.to_string(),
    ];
    args.extend(["--runs-dir".to_owned(), runs_dir.display().to_string()]);
    args.extend(sweep.selection_args());
    args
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
fn labels_line(job: &Job) -> String {
    let labels: Vec<String> = job.labels.iter().map(|(k, v)| format!("{k}={v}")).collect();
    labels.join(" ")
}

fn bar_style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .expect("valid template")
        .progress_chars("=> ")
}

/// Runs every job of `sweep` not yet done, `parallel` at a time, with progress on stderr.
pub fn run_sweep(sweep: &Sweep, runs_dir: &Path, parallel: usize) -> Result<Summary> {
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
    // indicatif hides the bars when stderr is not a terminal.
    let multi = MultiProgress::new();
    let total_steps: u64 = queue.iter().map(|j| j.config.total_steps()).sum();
    let overall = multi.add(ProgressBar::new(total_steps.max(1)));
    overall.set_style(bar_style("sweep {prefix} [{bar:30}] {percent}% {msg} eta {eta}"));
    overall.set_prefix(sweep.name.clone());
    // A line per finished job: above the bars on a terminal, alone in a log file (bars hidden).
    let say = |line: String| {
        if multi.is_hidden() {
            eprintln!("{line}");
        } else {
            let _ = multi.println(line);
        }
    };
    if multi.is_hidden() {
        say(format!(
            "sweep {}: {} jobs to run, {} at a time, {} already done, {} copied from other sweeps",
            sweep.name,
            queue.len(),
            parallel.max(1),
            summary.skipped,
            summary.copied
        ));
    }
    let finished_steps = Arc::new(Mutex::new(0u64));
    let mut running: Vec<(usize, Child, PathBuf, Instant, std::thread::JoinHandle<()>)> = Vec::new();
    let mut pending = queue.len();
    loop {
        while running.len() < parallel.max(1) && !queue.is_empty() {
            let job = queue.pop_front().expect("non-empty");
            let dir = job_dir(runs_dir, sweep, job);
            let log = dir.join("stderr.log");
            if is_running(&dir) {
                pending -= 1;
                summary.elsewhere += 1;
                say(format!(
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
                    say(format!(
                        "job {} ({}): FAILED to start: {why}",
                        job.index,
                        labels_line(job)
                    ));
                    summary.failed.push((job.index, why));
                    continue;
                }
            };
            let stdout = child.stdout.take().expect("piped stdout");
            let bar = multi.add(ProgressBar::new(job.config.total_steps().max(1)));
            bar.set_style(bar_style("  job {prefix} [{bar:25}] {pos}/{len} {msg}"));
            bar.set_prefix(format!("{:>3} {}", job.index, labels_line(job)));
            let (overall, finished_steps) = (overall.clone(), finished_steps.clone());
            let reader = std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if let Ok(p) = serde_json::from_str::<JobProgress>(&line) {
                        bar.set_position(p.step);
                        bar.set_message(p.message());
                        let done = *finished_steps.lock().expect("counter");
                        overall.set_position(done + p.step);
                    }
                }
                bar.finish_and_clear();
            });
            running.push((job.index, child, dir, Instant::now(), reader));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut still = Vec::new();
        for (index, mut child, dir, started, reader) in running {
            match child.try_wait()? {
                None => still.push((index, child, dir, started, reader)),
                Some(status) => {
                    let _ = reader.join();
                    pending -= 1;
                    let job = sweep.job(index)?;
                    *finished_steps.lock().expect("counter") += job.config.total_steps();
                    let wall = started.elapsed().as_secs_f64();
                    let outcome = if status.success() {
                        summary.done += 1;
                        format!("{} steps in {wall:.0} s", job.config.total_steps())
                    } else if is_running(&dir) {
                        // Another launcher took the job between our check and our start.
                        summary.elsewhere += 1;
                        "being run by another process; left to it".to_owned()
                    } else {
                        let why = failure_reason(&dir, status);
                        if let Err(e) = mark_failed(&dir, &format!("{why}\n(full log in stderr.log)\n")) {
                            say(format!("could not write FAILED for job {index}: {e:#}"));
                        }
                        summary.failed.push((index, why.clone()));
                        format!("FAILED: {why}")
                    };
                    let counts = format!(
                        "{} done, {} failed, {pending} to go",
                        summary.done,
                        summary.failed.len()
                    );
                    say(format!("job {index} ({}): {outcome}; {counts}", labels_line(job)));
                    overall.set_message(counts);
                }
            }
        }
        running = still;
    }
    overall.finish_and_clear();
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
        None => format!("no message ({exit})"),
    }
}

/// "exit status 1", or "killed by signal 9 (SIGKILL)".
fn describe_exit(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(signal) = status.signal() {
            let name = match signal {
                1 => "SIGHUP",
                2 => "SIGINT",
                3 => "SIGQUIT",
                6 => "SIGABRT",
                9 => "SIGKILL",
                11 => "SIGSEGV",
                15 => "SIGTERM",
                24 => "SIGXCPU",
                _ => "another signal",
            };
            return format!("killed by signal {signal} ({name})");
        }
    }
    match status.code() {
        Some(code) => format!("exit status {code}"),
        None => "no exit status".into(),
    }
}
