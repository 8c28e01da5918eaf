use std::process::ExitCode;

use clap::Parser;
use obslearn::cli::Cli;

fn main() -> ExitCode {
    // `obslearn sweep --dry-run | head` should stop quietly, as other command-line tools do.
    #[cfg(unix)]
    // SAFETY: restores the default SIGPIPE action before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    obslearn::cli::run(Cli::parse())
}
