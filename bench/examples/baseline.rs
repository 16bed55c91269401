//! Runs the threads baseline once and prints its loop latency — a quick look, not `hmas
//! bench` (the Unix-socket one is `hmas run --link uds --stats`).
//!
//!     cargo build --release -p hmas-bench --examples
//!     target/release/examples/baseline SCENARIO TICKS WAIT [CPUS]
//!
//! `CPUS` (optional) is a comma list every role is pinned to, e.g. `0,1`.

use std::path::Path;
use std::process::ExitCode;

use hmas_bench::{threads, Baseline, BenchError, Settings};
use hmas_plumbing::process::LoadError;
use hmas_runtime::wait::ParseWaitError;

/// Why the baseline did not run.
#[derive(Debug, thiserror::Error)]
enum Failed {
    /// Too few arguments.
    #[error("usage: baseline SCENARIO TICKS WAIT [CPUS]")]
    Usage,
    /// TICKS is no number: as given.
    #[error("TICKS `{0}`: not a number")]
    Ticks(String),
    /// WAIT is no wait strategy.
    #[error("WAIT: {0}")]
    Wait(#[source] ParseWaitError),
    /// CPUS is no list of CPUs: as given.
    #[error("CPUS `{0}`: not a CPU list")]
    Cpus(String),
    /// The scenario does not load.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The baseline failed.
    #[error(transparent)]
    Bench(#[from] BenchError),
}

fn run() -> Result<(), Failed> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, ticks, wait, rest @ ..] = args.as_slice() else {
        return Err(Failed::Usage);
    };
    let s = Settings {
        ticks: (ticks.parse()).map_err(|_| Failed::Ticks(ticks.clone()))?,
        wait: wait.parse().map_err(Failed::Wait)?,
        ..Settings::default()
    };
    let cpus: Option<Vec<usize>> = match rest.first() {
        None => None,
        Some(l) => Some(
            l.split(',')
                .map(|c| c.parse().map_err(|_| Failed::Cpus(l.clone())))
                .collect::<Result<_, _>>()?,
        ),
    };
    let place = move |_: &str| cpus.clone();
    let path = Path::new(scenario);
    let loaded = hmas_plumbing::load(path)?;
    let b: Baseline = threads(&loaded.model, &s, &place)?;
    let (st, l) = (&b.stats, &b.stats.loop_us);
    println!(
        "threads wait={wait} N={} ticks={} measured={} p50={:.1}us p90={:.1}us p99={:.1}us max={:.1}us wall={:.3}s",
        loaded.model.agents(),
        st.ticks,
        st.measured,
        l.p50,
        l.p90,
        l.p99,
        l.max,
        st.seconds
    );
    println!(
        "  wake p50={:.1}us p99={:.1}us  reply p50={:.1}us p99={:.1}us",
        st.wake_us.p50, st.wake_us.p99, st.reply_us.p50, st.reply_us.p99
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("baseline: error: {e}");
            ExitCode::FAILURE
        }
    }
}
