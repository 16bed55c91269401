//! `hmas-uds-agent` — one agent process of the Unix-domain-socket baseline of `hmas bench`
//! (see `hmas_bench::uds_agent`): the plant (`hmas_bench::uds`) starts N of them.
//!
//! Exit codes: 0 when the plant said stop, 1 when the run failed, 2 on a bad argument.

use std::process::ExitCode;

use hmas_bench::uds_agent::{parse, run, Parsed, USAGE};

fn main() -> ExitCode {
    match parse(std::env::args().skip(1)) {
        Ok(Parsed::Help) => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Ok(Parsed::Run(args)) => match run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("hmas-uds-agent: error: {e}");
                ExitCode::from(1)
            }
        },
        Err(e) => {
            eprintln!("hmas-uds-agent: error: {e}\n{USAGE}");
            ExitCode::from(2)
        }
    }
}
