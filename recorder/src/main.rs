//! `hmas-recorder`: the recorder of a run, started by `hmas run --out FILE`.

use clap::Parser;
use hmas_bus::process;
use hmas_links::Common;
use hmas_recorder::RecordOptions;
use std::path::PathBuf;
use std::process::ExitCode;

/// The recorder of an hmas run: every service in, MCAP out. Started by `hmas run --out`.
#[derive(Parser, Debug)]
#[command(name = "hmas-recorder", version)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long)]
    out: PathBuf,
    /// Record state and scene only every k-th tick (metrics and events always).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    record_every: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let opts = RecordOptions {
        record_every: args.record_every,
        run: Some(args.common.mode),
        ..RecordOptions::default()
    };
    let result = process::load(&args.common.scenario)
        .map_err(|e| e.to_string())
        .and_then(|l| {
            let w = hmas_recorder::live::run(&args.common, &l, &args.out, opts)
                .map_err(|e| e.to_string())?;
            eprintln!(
                "hmas-recorder: wrote {} ({} messages, {} bytes)",
                args.out.display(),
                w.messages,
                w.bytes
            );
            Ok(())
        });
    // Asked to stop, the recorder still finished its file: that is a success.
    match result {
        Err(_) if hmas_bus::wait::termination_requested() => ExitCode::SUCCESS,
        r => process::exit("hmas-recorder", r),
    }
}
