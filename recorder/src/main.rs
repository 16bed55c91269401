//! `hmas-recorder`: the recorder of a run, started by `hmas run --out FILE` and/or
//! `hmas run --live ADDR`.

use clap::Parser;
use hmas_format::RecordOptions;
use hmas_links::Args as LinkArgs;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

/// The recorder of an hmas run: every service in, MCAP out, and/or a live view over the
/// Foxglove WebSocket protocol. Started by `hmas run --out` / `--live`.
#[derive(Parser, Debug)]
#[command(name = "hmas-recorder", version)]
#[command(group = clap::ArgGroup::new("outputs").required(true).multiple(true).args(["out", "live"]))]
struct Args {
    #[command(flatten)]
    run: LinkArgs,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Serve the run live over the Foxglove WebSocket protocol on this address.
    #[arg(long, value_name = "ADDR")]
    live: Option<SocketAddr>,
    /// Record state and scene only every k-th tick (metrics and events always).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    record_every: u64,
    /// How the file's chunks are compressed: zstd, lz4 or none.
    #[arg(long, default_value = "zstd", value_parser = clap::value_parser!(hmas_format::Compression))]
    compression: hmas_format::Compression,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let opts = RecordOptions {
        record_every: args.record_every,
        compression: args.compression,
        run: Some(args.run.common.mode),
        ..RecordOptions::default()
    };
    let outputs = hmas_recorder::live::Outputs {
        out: args.out.as_deref(),
        live: args.live,
    };
    hmas_plumbing::process::main("hmas-recorder", &args.run.common.scenario, |loaded| {
        let w = hmas_recorder::live::run(&args.run, loaded, outputs, opts)?;
        if let Some(out) = &args.out {
            eprintln!(
                "hmas-recorder: wrote {} ({} messages, {} bytes)",
                out.display(),
                w.messages,
                w.bytes
            );
        }
        Ok::<(), hmas_recorder::live::LiveError>(())
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_arguments_are_well_formed() {
        <super::Args as clap::CommandFactory>::command().debug_assert();
    }
}
