//! `obslearn view`: opens recordings in rerun's viewer (the `rerun` program of rerun-sdk, the
//! version the files are written with): the native viewer where a display is there, else, or
//! with `--web`, rerun's web viewer served on this machine, whose address is printed.

use std::io::{BufRead, BufReader};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use crate::recording::RERUN_VERSION;

/// The program that opens recordings; `OBSLEARN_RERUN` names another (a venv's, say).
pub const RERUN_PROGRAM_VARIABLE: &str = "OBSLEARN_RERUN";

/// How long the web viewer may take to start serving.
const WEB_START: Duration = Duration::from_secs(60);

/// What `obslearn view` opens, and how.
pub struct ViewRequest<'a> {
    /// A `.rrd` file, or a job folder (its stages' episode recordings and training curves).
    pub path: &'a Path,
    /// Serve rerun's web viewer instead of starting the native one.
    pub web: bool,
    /// The web viewer's HTTP port; 0 picks a free one.
    pub port: u16,
}

/// The recordings `path` stands for: the file itself, or a job folder's `stage-K/recording.rrd`
/// (in stage order) and `training/*.rrd`.
pub fn recordings_in(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_file() {
        if path.extension().is_none_or(|e| e != "rrd") {
            bail!(
                "{}: not a recording (a .rrd file or a job folder)",
                path.display()
            );
        }
        return Ok(vec![path.to_owned()]);
    }
    if !path.is_dir() {
        bail!("{}: no such file or folder", path.display());
    }
    let listed = |dir: &Path| -> Result<Vec<PathBuf>> {
        if !dir.is_dir() {
            return Ok(Vec::new());
        }
        let mut entries = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .map(|e| e.map(|e| e.path()))
            .collect::<std::io::Result<Vec<_>>>()
            .with_context(|| format!("reading {}", dir.display()))?;
        entries.sort();
        Ok(entries)
    };
    let stage_number = |p: &PathBuf| {
        let name = p.file_name()?.to_str()?;
        name.strip_prefix("stage-")?.parse::<usize>().ok()
    };
    let mut stages: Vec<(usize, PathBuf)> = listed(path)?
        .into_iter()
        .filter_map(|p| Some((stage_number(&p)?, p.join("recording.rrd"))))
        .filter(|(_, rrd)| rrd.is_file())
        .collect();
    stages.sort();
    let training = listed(&path.join("training"))?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "rrd"));
    let files: Vec<PathBuf> = stages.into_iter().map(|(_, rrd)| rrd).chain(training).collect();
    if files.is_empty() {
        bail!(
            "{}: no recordings (a job folder holds stage-K/recording.rrd and training/*.rrd; \
             `obslearn record JOB_DIR -o FILE.rrd` writes one)",
            path.display()
        );
    }
    Ok(files)
}

/// Whether a native viewer window can open here.
fn has_display() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|d| !d.is_empty()))
}

/// The `rerun` program to run.
fn rerun_program() -> PathBuf {
    std::env::var_os(RERUN_PROGRAM_VARIABLE).map_or_else(|| PathBuf::from("rerun"), PathBuf::from)
}

/// `rerun` with `args`, ended with this process (on Linux). rerun-sdk's `rerun` is a Python
/// wrapper that starts the viewer as its own child: a Ctrl-C reaches both (one process
/// group), and a caller that stops `obslearn view` otherwise ends its process group.
fn rerun_command(args: &[std::ffi::OsString]) -> Command {
    let mut command = Command::new(rerun_program());
    command.args(args);
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
    }
    command
}

fn spawn(mut command: Command) -> Result<Child> {
    command.spawn().map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => anyhow::anyhow!(
            "`{}` not found: install rerun's viewer with `pip install rerun-sdk=={RERUN_VERSION}` \
             (or name the program in {RERUN_PROGRAM_VARIABLE})",
            rerun_program().display()
        ),
        _ => anyhow::anyhow!("starting `{}`: {e}", rerun_program().display()),
    })
}

/// A free TCP port on the loopback interface, held until the listener is dropped (so that two
/// ports chosen one after the other differ).
fn free_port() -> Result<(TcpListener, u16)> {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).context("finding a free port")?;
    let port = listener.local_addr()?.port();
    Ok((listener, port))
}

/// The address of the web viewer on `web_port` showing what the gRPC server on `grpc_port`
/// holds.
pub fn web_viewer_url(web_port: u16, grpc_port: u16) -> String {
    format!("http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy")
}

/// Opens the recordings: blocks until the viewer is closed (or, for the web viewer, until this
/// process is stopped, Ctrl-C).
pub fn view(request: &ViewRequest, mut announce: impl FnMut(&str)) -> Result<()> {
    let files = recordings_in(request.path)?;
    let mut args: Vec<std::ffi::OsString> = Vec::new();
    if !request.web && has_display() {
        args.extend(files.iter().map(|f| f.clone().into_os_string()));
        announce(&format!("opening {} recording(s) in rerun's viewer", files.len()));
        let status = spawn(rerun_command(&args))?.wait()?;
        if !status.success() {
            bail!("`{}` ended with {status}", rerun_program().display());
        }
        return Ok(());
    }
    let web = (request.port == 0).then(free_port).transpose()?;
    let web_port = web.as_ref().map_or(request.port, |(_, port)| *port);
    let (grpc, grpc_port) = free_port()?;
    // Released for rerun to take, both chosen.
    drop((web, grpc));
    for flag in [
        "--serve-web".to_owned(),
        "--bind".to_owned(),
        "127.0.0.1".to_owned(),
        "--port".to_owned(),
        grpc_port.to_string(),
        "--web-viewer-port".to_owned(),
        web_port.to_string(),
    ] {
        args.push(flag.into());
    }
    args.extend(files.iter().map(|f| f.clone().into_os_string()));
    let mut command = rerun_command(&args);
    command.stdout(Stdio::null()).stderr(Stdio::piped());
    let mut child = spawn(command)?;
    // rerun's log, kept to say why it stopped if it does.
    let stderr = child.stderr.take().expect("piped");
    let log = std::thread::spawn(move || {
        BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
            .filter(|l| l.contains("ERROR") || l.contains("Error") || l.contains("error"))
            .collect::<Vec<_>>()
    });
    let started = Instant::now();
    let address = SocketAddr::from((Ipv4Addr::LOCALHOST, web_port));
    while TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_err() {
        if let Some(status) = child.try_wait()? {
            let errors = log.join().unwrap_or_default();
            bail!(
                "`{}` ended with {status} before serving the web viewer{}",
                rerun_program().display(),
                if errors.is_empty() {
                    String::new()
                } else {
                    format!(": {}", errors.join("; "))
                }
            );
        }
        if started.elapsed() > WEB_START {
            let _ = child.kill();
            bail!("rerun's web viewer did not start serving on port {web_port} within {WEB_START:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    announce(&format!(
        "rerun's web viewer, showing {} recording(s): open {} in a browser (Ctrl-C stops it)",
        files.len(),
        web_viewer_url(web_port, grpc_port)
    ));
    let status = child.wait()?;
    if !status.success() {
        bail!("`{}` ended with {status}", rerun_program().display());
    }
    Ok(())
}
