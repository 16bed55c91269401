//! `hmas completions SHELL`: the shell's completion script for `hmas`, generated from the same
//! clap definitions that parse the command line, so it never falls behind a new option.

use clap::CommandFactory;
use clap_complete::Shell;
use std::process::ExitCode;

/// Prints the completion script for `shell` on stdout.
pub fn print(shell: Shell) -> ExitCode {
    let mut command = crate::Cli::command();
    clap_complete::generate(shell, &mut command, "hmas", &mut std::io::stdout());
    ExitCode::SUCCESS
}
