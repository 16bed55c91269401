//! Round trip of one hop pair between two processes over iceoryx2 (hmas-iceoryx2), with a chosen wait
//! strategy: the floor under one lockstep tick.
//!
//! ```text
//! cargo run --release -p hmas-iceoryx2 --example ping_pong -- ping [--wait W] [--rounds N]
//!     [--warmup N] [--pong-cpu C] [--base DIR]
//! ```
//!
//! `ping` cleans what dead runs left under the base, creates a run (printing its id), starts
//! `pong` as a second process (`<this exe> pong --run ID …`, under `taskset -c C` with
//! `--pong-cpu C`), measures and prints the statistics. Pin ping itself with
//! `taskset -c 0 …`; pong inherits that placement unless `--pong-cpu` is given.

use std::path::PathBuf;
use std::process::{Command, ExitCode, ExitStatus};

use hmas_iceoryx2::pingpong::{self, Settings};
use hmas_iceoryx2::run::Leftovers;
use hmas_plumbing::run::{cleanup_stale, Run, RunError, DEFAULT_BASE};
use hmas_runtime::wait::ParseWaitError;
use hmas_runtime::LinkError;

/// A flag's value that does not parse.
#[derive(Debug, thiserror::Error)]
enum BadFlag {
    /// `--wait`: no wait strategy.
    #[error(transparent)]
    Wait(#[from] ParseWaitError),
    /// `--rounds`, `--warmup`: no count.
    #[error(transparent)]
    Count(#[from] std::num::ParseIntError),
    /// No such flag.
    #[error("unknown flag {0}")]
    Unknown(String),
}

/// Why ping or pong failed.
#[derive(Debug, thiserror::Error)]
enum Failed {
    /// The run could not be cleaned up after, made or joined.
    #[error(transparent)]
    Run(#[from] RunError),
    /// This executable, to start pong with, cannot be found.
    #[error(transparent)]
    Exe(std::io::Error),
    /// Pong could not be started.
    #[error("starting pong: {0}")]
    Start(#[source] std::io::Error),
    /// Waiting for pong failed.
    #[error(transparent)]
    Wait(std::io::Error),
    /// The round trips failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Pong failed.
    #[error("pong ended with {0}")]
    Pong(ExitStatus),
}

fn usage() -> ExitCode {
    eprintln!(
        "usage: ping_pong ping [--wait block|spin-then-block|yield|spin] [--rounds N] \
         [--warmup N] [--pong-cpu C] [--base DIR]\n       ping_pong pong --run ID [--wait W] \
         [--base DIR]"
    );
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(role) = args.first().cloned() else {
        return usage();
    };
    let mut settings = Settings::default();
    let mut base = PathBuf::from(DEFAULT_BASE);
    let mut run_id = None;
    let mut pong_cpu = None;
    let mut it = args[1..].iter();
    while let Some(flag) = it.next() {
        let Some(value) = it.next() else {
            return usage();
        };
        let ok = match flag.as_str() {
            "--wait" => value
                .parse()
                .map(|w| settings.wait = w)
                .map_err(BadFlag::from),
            "--rounds" => value
                .parse()
                .map(|n| settings.rounds = n)
                .map_err(BadFlag::from),
            "--warmup" => value
                .parse()
                .map(|n| settings.warmup = n)
                .map_err(BadFlag::from),
            "--base" => {
                base = PathBuf::from(value);
                Ok(())
            }
            "--run" => {
                run_id = Some(value.clone());
                Ok(())
            }
            "--pong-cpu" => {
                pong_cpu = Some(value.clone());
                Ok(())
            }
            _ => Err(BadFlag::Unknown(flag.clone())),
        };
        if let Err(e) = ok {
            eprintln!("ping_pong: {flag} {value}: {e}");
            return usage();
        }
    }
    settings.rounds = settings.rounds.max(1);
    let result = match role.as_str() {
        "ping" => ping(&base, &settings, pong_cpu.as_deref()),
        "pong" => match run_id {
            Some(id) => Run::join(&base, &id)
                .map_err(Failed::from)
                .and_then(|run| Ok(pingpong::pong(&run, &settings)?)),
            None => return usage(),
        },
        _ => return usage(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ping_pong {role}: {e}");
            ExitCode::FAILURE
        }
    }
}

fn ping(base: &std::path::Path, settings: &Settings, pong_cpu: Option<&str>) -> Result<(), Failed> {
    let cleaned = cleanup_stale(base, &Leftovers)?;
    if !cleaned.runs.is_empty() {
        eprintln!("cleaned dead runs {:?}", cleaned.runs);
    }
    let run = Run::create(base, &Leftovers)?;
    println!("run id {}", run.id());
    let exe = std::env::current_exe().map_err(Failed::Exe)?;
    let mut cmd = match pong_cpu {
        Some(cpu) => {
            let mut c = Command::new("taskset");
            c.args(["-c", cpu]).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    let wait = settings.wait.to_string();
    let base_s = base.to_string_lossy().into_owned();
    cmd.args([
        "pong",
        "--run",
        run.id(),
        "--wait",
        &wait,
        "--base",
        &base_s,
    ]);
    let mut child = cmd.spawn().map_err(Failed::Start)?;
    let stats = pingpong::ping(&run, settings);
    let status = child.wait().map_err(Failed::Wait)?;
    let stats = stats?;
    if !status.success() {
        return Err(Failed::Pong(status));
    }
    println!("wait {}: {stats}", settings.wait);
    Ok(())
}
