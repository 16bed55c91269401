//! `hmas`: the command line of hmas. Thin on purpose: it parses arguments, reads files and
//! prints; the libraries do the work (the model, the supervisor, the recording format, the
//! replay, the plots, the bench).

mod bench;
mod check;
mod completions;
mod console;
mod interrupt;
mod launch;
mod load;
mod logs;
mod progress;
mod recover;
mod replay;
mod runs;
mod sim;
mod top;
mod value;
mod watch;

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// hmas runs the H∞ formation controller of Xue, Yao & Wang (2013) for hybrid multi-agent
/// systems: formations, switching, obstacle avoidance, the H∞ index — and records runs as
/// MCAP for Foxglove and scripts.
#[derive(Parser)]
#[command(name = "hmas", version)]
struct Cli {
    /// The most ticks a scenario may ask for (`duration` / `dt`); more is refused with an
    /// error before anything runs.
    #[arg(long, global = true, value_name = "N", default_value_t = load::DEFAULT_MAX_TICKS)]
    max_ticks: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs a scenario (or a ρ × δ sweep file) in one process and prints a summary.
    ///
    /// The summary holds the ticks run, the final time and positions, γ_T (the left side of
    /// (13)), the least clearance and separation, penetrations, φ̄ and every event with its
    /// tick and outcome. A sweep file (`[sweep] base = …, rho = […], delta = […]`) runs every
    /// grid point on all cores and prints the γ_T table. With `--out`, the run is recorded as
    /// MCAP (docs/recording.md); Ctrl-C or SIGTERM stops the run and still finishes the file.
    Sim {
        /// The scenario or sweep file (TOML).
        scenario: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Record the run to this MCAP file (for a sweep: a directory, one file per point
        /// plus `sweep.json`).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Record state and scene only every K-th tick (metrics and events: every tick).
        #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        record_every: u64,
        /// How the recording's chunks are compressed: zstd (the default), lz4 or none; the
        /// messages are the same (BENCHMARKS.md, "Compression", says what each costs).
        #[arg(long, value_name = "HOW", default_value = "zstd", value_parser = clap::value_parser!(hmas_format::Compression))]
        compression: hmas_format::Compression,
    },
    /// Runs a scenario as processes: plant, coordinator, recorder and one process per agent,
    /// talking over iceoryx2 shared memory.
    ///
    /// Prints the run id alone on the first line of stdout (for `hmas event --run`,
    /// `hmas stop` and `hmas logs`; also on stderr), on a terminal a progress line, waits until every process is
    /// connected, runs to the end and stops them all. In lockstep the recording equals that
    /// of `hmas sim` on every deterministic channel, byte for byte. Ctrl-C or SIGTERM, or any
    /// process dying, stops every process, finishes the recording, leaves nothing in /dev/shm
    /// and exits non-zero saying why (which process, which signal or exit code).
    Run(launch::Options),
    /// Measures the control-loop latency of the runtime on a generated scenario.
    ///
    /// Runs the processes of `hmas run` (N agents keeping a ring; no recording) and reports
    /// the loop latency per tick — the plant publishing State(k) until it holds every
    /// Control(k) — with p50, p90, p99, p99.9 and max over the ticks after a warm-up of 100,
    /// and per agent the wake-up (State(k) published → agent has it) and the reply (→ Control(k)
    /// sent). Lockstep measures against, in the same invocation with the same wait strategy
    /// and placement: one hop of a two-process iceoryx2 ping-pong (the floor), the same loops
    /// as threads over crossbeam, and the same protocol over Unix domain sockets. Real time
    /// runs at 1 kHz and counts the deadline misses. `--sweep` measures N = 1, 4, 16, 64 ×
    /// every wait strategy × four placements and writes bench.json, bench.md and latency.svg/png
    /// into `--out`.
    Bench(bench::Args),
    /// The floor's second process (started by `hmas bench`).
    #[command(hide = true)]
    BenchPong {
        /// The run.
        #[arg(long)]
        run: String,
        /// The wait strategy.
        #[arg(long)]
        wait: hmas_runtime::wait::WaitStrategy,
    },
    /// A side of `hmas bench --hosts`'s floor: `pong ENDPOINT` listens and answers, `ping
    /// ENDPOINT` connects and prints the zenoh round trips' percentiles as JSON.
    #[command(hide = true)]
    BenchZenoh {
        /// ping or pong.
        role: String,
        /// The zenoh endpoint (`tcp/10.77.0.2:7448`).
        endpoint: String,
    },
    /// Sends an event to a running run and prints the coordinator's reply.
    ///
    /// The coordinator decides it on the next tick: taken (in force from which tick), refused
    /// (why: no edge from the current formation on this label) or deferred (the dwell time;
    /// until when). Exits 0 when taken or deferred, 1 when refused.
    Event {
        /// The event label (an edge label of the scenario's automaton).
        label: String,
        /// The run (see `hmas ps`); may be left out when only one run is live.
        #[arg(long, value_name = "ID")]
        run: Option<String>,
        /// How long to wait for the reply, ms.
        #[arg(long, default_value_t = 5_000, value_name = "MS")]
        timeout_ms: u64,
    },
    /// Lists the live runs on this machine: id, agents, mode, wait strategy, scenario.
    Ps {
        /// Print one JSON array: per run its `id`, `pid` (the supervising hmas process),
        /// `agents`, `mode`, `wait`, `scenario` and `out` (null when unknown or not recorded).
        #[arg(long)]
        json: bool,
    },
    /// Stops a live run as Ctrl-C on its `hmas run` does: every process ends at its next
    /// wait, the recording is finished, the run's files are removed.
    ///
    /// Sends SIGINT to the hmas process that supervises the run and waits for it to end
    /// (that `hmas run` exits 130). Without RUN: the only live run, or the newest of several.
    Stop {
        /// The run (see `hmas ps`).
        run: Option<String>,
        /// How long to wait for the run to end, seconds; then an error (the run goes on
        /// ending).
        #[arg(long, default_value_t = 30.0, value_name = "S")]
        timeout_s: f64,
    },
    /// Shows what each process of a live run is doing, refreshed a few times a second.
    ///
    /// Per process: its role, pid, CPU share, resident memory, what it last said it was doing
    /// and how long ago, its loop (the plant) or reply (an agent host) time p50 / p99 over the
    /// last second, late ticks (the plant) or missed controls (an agent), how many ticks it is
    /// behind the plant (the recorder's buffer), and its fault state; above them the run's
    /// tick, simulated time, ticks/s, formation, coupling and events taken. Keys: s sorts (name, CPU, p99),
    /// q quits. The figures are the run's own (the plant's and the supervisor's, left in the
    /// run's directory); watching costs the run nothing but two small file reads.
    Top {
        /// The run (see `hmas ps`); default: the only or the newest live run.
        run: Option<String>,
        /// Print one snapshot and exit (looking twice, 0.3 s apart, for the CPU shares).
        #[arg(long)]
        once: bool,
        /// With --once: the snapshot as one JSON object (per process `name`, `role`, `pid`,
        /// `cpu_percent`, `rss_mib`, `tick`, `phase`, `beat_age_ms`, `state`, `external`,
        /// `loop_us`, `reply_us`, `wake_us` (`p50`, `p99`, `max`), `late_or_missed`,
        /// `behind`; for the run `tick`, `ticks`, `t`, `ticks_per_s`, `formation`,
        /// `coupling`, `events`, `late`, `missed`, `rejected`).
        #[arg(long, requires = "once")]
        json: bool,
        /// How often the view is redrawn, ms.
        #[arg(long, default_value_t = 500, value_name = "MS", value_parser = clap::value_parser!(u64).range(50..=60_000))]
        interval_ms: u64,
    },
    /// Prints a live channel's messages as they go, decoded as `replay cat` prints them.
    ///
    /// The channels are a recording's: /hmas/state, /hmas/metrics, /hmas/events,
    /// /hmas/latency, /foxglove/scene; each message is the very body the run's recording would
    /// hold for that tick (a watch started at tick 0 numbers them as the file does). The run
    /// never waits for a watcher: one that falls behind (a slow terminal, a paused pipe)
    /// misses ticks and says how many at the end. iceoryx2 runs only. Ends with the run,
    /// after --count messages, or on Ctrl-C.
    Echo {
        #[command(flatten)]
        channel: watch::LiveChannel,
        /// One JSON object a line, as `hmas replay cat` prints them (`topic`, `sequence`,
        /// `log_time`, `publish_time`, `data`); default: the topic, the time and the data.
        #[arg(long)]
        json: bool,
        /// End after this many messages.
        #[arg(long, short = 'n', value_name = "N")]
        count: Option<u64>,
    },
    /// Prints a live channel's rate once a second: messages per second and the interval's
    /// min, max, mean and standard deviation.
    ///
    /// The intervals are between the plant's publications of the ticks that carry the
    /// channel's messages, by the plant's clock (not when this process read them), so they
    /// are the run's own. The run never waits for this watcher. iceoryx2 runs only.
    Hz {
        #[command(flatten)]
        channel: watch::LiveChannel,
        /// One JSON object a report (`topic`, `messages`, `hz`, `min_ms`, `max_ms`,
        /// `mean_ms`, `std_ms`).
        #[arg(long)]
        json: bool,
        /// End after this many reports.
        #[arg(long, short = 'n', value_name = "N")]
        count: Option<u64>,
    },
    /// Prints what the processes of a run wrote on stderr, each line prefixed with its process.
    ///
    /// A live run's logs come from its directory (the last MiB or so of each process); after
    /// the run, from the file `hmas run --out F` leaves beside the recording, `F.log` (RUN may
    /// name F or F.log).
    Logs {
        /// The run (see `hmas ps`), or a recording or its log file; default: the only or the
        /// newest live run.
        run: Option<String>,
        /// Only the processes of this role: plant, coordinator, recorder, agent, or one agent
        /// as agent-I (I from 0).
        #[arg(long, value_name = "R")]
        role: Option<String>,
        /// Keep printing what the processes write until the run ends.
        #[arg(long, short)]
        follow: bool,
    },
    /// Validates a scenario and reports constraint (5), the dt bound, LMI (14) and γ*.
    ///
    /// φ̄ and γ_T for the LMI and the certificate are measured on a full simulated run.
    Check {
        /// The scenario file (TOML).
        scenario: PathBuf,
    },
    /// Rebuilds a valid, indexed recording from a truncated or damaged one.
    Recover {
        /// The broken recording.
        broken: PathBuf,
        /// Where to write the repaired recording.
        #[arg(short, long, value_name = "FIXED")]
        output: PathBuf,
    },
    /// Reads a recording: info, plots, bit-for-bit verification, CSV export.
    Replay {
        #[command(subcommand)]
        what: replay::Replay,
    },
    /// Prints the shell completion script for hmas on stdout.
    ///
    /// bash: `source <(hmas completions bash)`, or save it as
    /// `~/.local/share/bash-completion/completions/hmas`; zsh: save it as `_hmas` in a directory
    /// of `$fpath`; fish: `hmas completions fish > ~/.config/fish/completions/hmas.fish`.
    Completions {
        /// The shell: bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
}

/// A reader that went away (`hmas check … | head -1`) ends the output quietly, as Unix tools
/// do: `println!` to a closed pipe panics, and this hook turns that one panic into an exit.
fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info.to_string();
        if msg.contains("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info)
    }));
}

fn main() -> ExitCode {
    quiet_on_broken_pipe();
    let cli = Cli::parse();
    let _ = load::MAX_TICKS.set(cli.max_ticks);
    let result = match cli.command {
        Command::Sim {
            scenario,
            json,
            out,
            record_every,
            compression,
        } => sim::run(&scenario, json, out.as_deref(), record_every, compression),
        Command::Run(opts) => launch::run(&opts),
        Command::Event {
            label,
            run,
            timeout_ms,
        } => runs::event(
            Path::new(hmas_plumbing::DEFAULT_BASE),
            &label,
            run.as_deref(),
            Duration::from_millis(timeout_ms),
        ),
        Command::Bench(args) => bench::run(&args),
        Command::BenchPong { run, wait } => bench::pong(&run, wait),
        Command::BenchZenoh { role, endpoint } => bench::zenoh(&role, &endpoint),
        Command::Ps { json } => runs::ps(Path::new(hmas_plumbing::DEFAULT_BASE), json),
        Command::Stop { run, timeout_s } => Duration::try_from_secs_f64(timeout_s)
            .map_err(|_| {
                anyhow::anyhow!("--timeout-s {timeout_s}: must be a number of seconds, 0 or more")
            })
            .and_then(|timeout| {
                runs::stop(
                    Path::new(hmas_plumbing::DEFAULT_BASE),
                    run.as_deref(),
                    timeout,
                )
            }),
        Command::Top {
            run,
            once,
            json,
            interval_ms,
        } => top::run(
            Path::new(hmas_plumbing::DEFAULT_BASE),
            run.as_deref(),
            once,
            json,
            Duration::from_millis(interval_ms),
        ),
        Command::Echo {
            channel,
            json,
            count,
        } => watch::echo(
            Path::new(hmas_plumbing::DEFAULT_BASE),
            &channel,
            json,
            count,
        ),
        Command::Hz {
            channel,
            json,
            count,
        } => watch::hz(
            Path::new(hmas_plumbing::DEFAULT_BASE),
            &channel,
            json,
            count,
        ),
        Command::Logs { run, role, follow } => logs::run(
            Path::new(hmas_plumbing::DEFAULT_BASE),
            run.as_deref(),
            role.as_deref(),
            follow,
        ),
        Command::Check { scenario } => check::run(&scenario).map(|()| ExitCode::SUCCESS),
        Command::Recover { broken, output } => {
            recover::run(&broken, &output).map(|()| ExitCode::SUCCESS)
        }
        Command::Replay { what } => replay::run(what),
        Command::Completions { shell } => Ok(completions::print(shell)),
    };
    result.unwrap_or_else(|e| {
        eprintln!("hmas: error: {}", in_words(&e));
        ExitCode::FAILURE
    })
}

/// An error and its causes on one line, each cause once: an error that already says its
/// cause (`path: No such file or directory`) is not followed by it again.
fn in_words(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain().map(ToString::to_string) {
        if !line.ends_with(&cause) {
            if !line.is_empty() {
                line += ": ";
            }
            line += &cause;
        }
    }
    line
}

#[cfg(test)]
mod tests {
    /// An error that says its cause, as `hmas_plumbing::RunError::Io` does.
    #[derive(Debug)]
    struct AtPath(std::io::Error);

    impl std::fmt::Display for AtPath {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "/tmp/hmas/1-a: {}", self.0)
        }
    }

    impl std::error::Error for AtPath {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn each_cause_is_said_once() {
        let io = std::io::Error::from(std::io::ErrorKind::NotFound);
        let e = anyhow::Error::new(AtPath(io)).context("cannot start the run");
        assert_eq!(
            super::in_words(&e),
            "cannot start the run: /tmp/hmas/1-a: entity not found"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(super::in_words(&plain), "outer: inner");
    }
}
