//! The `mavdock` binary: parse the command line, run one subcommand, print the
//! error's cause chain and exit with a code that tells what went wrong.

use clap::Parser;
use mavdock::cli::{self, Cli};

fn main() -> std::process::ExitCode {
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
