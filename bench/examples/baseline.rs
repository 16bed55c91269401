//! Runs one baseline once and prints its loop latency — a quick look, not `hmas bench`.
//!
//!     cargo build --release -p hmas-bench --bins --examples
//!     target/release/examples/baseline threads|uds SCENARIO TICKS WAIT [CPUS]
//!
//! `CPUS` (optional) is a comma list every role is pinned to, e.g. `0,1`.

use std::path::Path;
use std::process::ExitCode;

use hmas_bench::{threads, uds, Baseline, Settings};

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [which, scenario, ticks, wait, rest @ ..] = args.as_slice() else {
        return Err("usage: baseline threads|uds SCENARIO TICKS WAIT [CPUS]".into());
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
    let loaded = hmas_bus::process::load(path).map_err(|e| e.to_string())?;
    let b: Baseline = match which.as_str() {
        "threads" => threads(&loaded.model, &s, &place)?,
        "uds" => uds(path, &loaded, &s, &place)?,
        other => return Err(format!("`{other}`: expected threads or uds")),
    };
    let q = |p: f64| b.hist.value_at_quantile(p) as f64 / 1e3;
    println!(
        "{which} wait={wait} N={} ticks={} measured={} p50={:.1}us p90={:.1}us p99={:.1}us max={:.1}us wall={:.3}s",
        loaded.model.agents(),
        b.ticks,
        b.hist.len(),
        q(0.5),
        q(0.9),
        q(0.99),
        b.hist.max() as f64 / 1e3,
        b.seconds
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
