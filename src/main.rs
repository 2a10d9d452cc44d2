//! The `mavdock` binary: parse the command line, run one subcommand, print the
//! error's cause chain and exit with a code that tells what went wrong.

use clap::Parser;
use mavdock::cli::{self, Cli};

fn main() -> std::process::ExitCode {
    restore_sigpipe();
    let cli = Cli::parse();
    match cli::run(cli) {
        Ok(code) => std::process::ExitCode::from(code),
        Err(err) => {
            eprintln!("mavdock: error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            std::process::ExitCode::from(mavdock::exit::code_of(&err))
        }
    }
}

/// `mavdock plan | head` must end quietly, as Unix tools do, not panic in
/// `print!` on EPIPE: Rust ignores SIGPIPE by default, so put it back. Sockets
/// are unaffected (std and tokio send with MSG_NOSIGNAL) and files and serial
/// lines never raise it.
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a
    // valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
