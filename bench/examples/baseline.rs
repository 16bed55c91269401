//! Runs the threads baseline once and prints its loop latency — a quick look, not `hmas
//! bench` (the Unix-socket one is `hmas run --link uds --stats`).
//!
//!     cargo build --release -p hmas-bench --examples
//!     target/release/examples/baseline SCENARIO TICKS WAIT [CPUS]
//!
//! `CPUS` (optional) is a comma list every role is pinned to, e.g. `0,1`.

use std::path::Path;
use std::process::ExitCode;

use hmas_bench::{threads, Baseline, Settings};

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, ticks, wait, rest @ ..] = args.as_slice() else {
        return Err("usage: baseline SCENARIO TICKS WAIT [CPUS]".into());
    };
    let s = Settings {
        ticks: ticks
            .parse()
            .map_err(|_| format!("TICKS `{ticks}`: not a number"))?,
        wait: wait.parse().map_err(|e| format!("WAIT: {e}"))?,
        ..Settings::default()
    };
    let cpus: Option<Vec<usize>> = match rest.first() {
        None => None,
        Some(l) => Some(
            l.split(',')
                .map(|c| c.parse().map_err(|_| format!("CPUS `{l}`: not a CPU list")))
                .collect::<Result<_, _>>()?,
        ),
    };
    let place = move |_: &str| cpus.clone();
    let path = Path::new(scenario);
    let loaded = hmas_plumbing::load(path).map_err(|e| e.to_string())?;
    let b: Baseline = threads(&loaded.model, &s, &place).map_err(|e| e.to_string())?;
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
