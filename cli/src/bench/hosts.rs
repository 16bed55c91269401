//! `hmas bench --hosts`: what a lockstep tick costs when agents are on another host, measured
//! on two hosts made of this machine ([`hmas_bench::netns`]: network namespaces joined by a
//! veth pair, each with its own shared memory) in one invocation, interleaved round by round:
//!
//! * the floor — a zenoh round trip of one state out and one control message back over the
//!   same pair (`hmas bench-zenoh`, [`hmas_zenoh::pingpong`]), the least a tick with remote
//!   agents can take more than one without;
//! * the run with every agent on host a (the plant's);
//! * the run with agents N/2 to N − 1 on host b (`hmas run --machines`, a bridge per host).
//!
//! Both hosts share this machine's CPUs, so the runs wait with `block`, unpinned.

use super::Args;
use anyhow::{bail, Context, Result};
use hmas_bench::netns::{self, Pair, ADDRESSES};
use hmas_runtime::Percentiles;
use serde::Serialize;
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

/// The port of the floor's pong on host b (the runs' bridge listens on host a's 7447).
const PONG_PORT: u16 = 7448;

/// What each process of a run waits at most (`--timeout-ms`), ms: both hosts start at once.
const TIMEOUT_MS: &str = "30000";

/// What one round measured.
#[derive(Clone, Debug, Serialize)]
pub struct Round {
    /// The zenoh round trip between the hosts, µs.
    pub floor_rtt_us: Percentiles,
    /// The loop latency with every agent on host a, µs.
    pub one_host_loop_us: Percentiles,
    /// The loop latency with agents N/2 to N − 1 on host b, µs.
    pub two_hosts_loop_us: Percentiles,
}

/// What `hmas bench --hosts` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// N.
    pub agents: usize,
    /// Host b's agents.
    pub remote: String,
    /// Ticks each run measured.
    pub ticks: u64,
    /// Each round, in order.
    pub rounds: Vec<Round>,
}

/// Runs `hmas bench --hosts`.
pub fn run(args: &Args) -> Result<ExitCode> {
    if let Some(why) = netns::unsupported() {
        bail!(
            "--hosts makes two network namespaces joined by a veth pair, which needs root, `ip` \
             (iproute2), `unshare` and `mount` (util-linux): {why}"
        );
    }
    let n = usize::from(args.agents);
    if n < 2 {
        bail!("--hosts: --agents {n}: half the agents go to host b, so at least 2 are needed");
    }
    let files = Files::write(n, args.ticks)?;
    let interrupt = crate::interrupt::Interrupt::listen()?;
    let pair = Pair::new("bench")?;
    let mut report = Report {
        agents: n,
        remote: format!("{}-{}", n / 2, n - 1),
        ticks: args.ticks,
        rounds: Vec::new(),
    };
    for r in 1..=args.rounds {
        let measured = (|| {
            Ok::<_, anyhow::Error>(Round {
                floor_rtt_us: floor(&pair)?,
                one_host_loop_us: files.one_host(&pair)?,
                two_hosts_loop_us: files.two_hosts(&pair)?,
            })
        })();
        // Ctrl-C reaches the runs too, which then fail: the rounds before are still reported.
        let round = match (measured, interrupt.received()) {
            (Ok(round), None) => round,
            (_, Some(_)) => {
                eprintln!(
                    "hmas: interrupted; reporting the {} round(s) measured",
                    r - 1
                );
                break;
            }
            (Err(e), None) => return Err(e),
        };
        eprintln!(
            "hmas: round {r} of {}: zenoh round trip p50 {:.0} µs; loop p50 {:.1} µs on one \
             host, {:.1} µs with agents {} on host b",
            args.rounds,
            round.floor_rtt_us.p50,
            round.one_host_loop_us.p50,
            round.two_hosts_loop_us.p50,
            report.remote
        );
        report.rounds.push(round);
    }
    match args.json {
        true => println!("{}", serde_json::to_string(&report)?),
        false => print!("{}", markdown(&report)),
    }
    Ok(ExitCode::SUCCESS)
}

/// The scenario and the launch file the runs share, in a directory of their own (outside
/// `/tmp/hmas`, which each host has a private one of), removed when dropped.
struct Files {
    dir: PathBuf,
}

impl Drop for Files {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Files {
    /// Writes a generated scenario of `n` agents measuring `ticks` and its launch file: agents
    /// 0 to N/2 − 1 on host a, the rest on host b.
    fn write(n: usize, ticks: u64) -> Result<Self> {
        let (text, _) = hmas_bench::scenario::generate(n, ticks + hmas_runtime::stats::WARMUP - 1)?;
        let dir = std::env::temp_dir().join(format!("hmas-bench-hosts-{}", std::process::id()));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let files = Self { dir };
        let launch = format!(
            "[[host]]\nname = \"a\"\nlisten = \"tcp/{}:7447\"\nagents = \"0-{}\"\n\n\
             [[host]]\nname = \"b\"\nagents = \"{}-{}\"\n",
            ADDRESSES[0],
            n / 2 - 1,
            n / 2,
            n - 1
        );
        for (path, text) in [(files.scenario(), text), (files.machines(), launch)] {
            std::fs::write(&path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(files)
    }

    /// The scenario.
    fn scenario(&self) -> PathBuf {
        self.dir.join("bench.toml")
    }

    /// The launch file of the run on two hosts.
    fn machines(&self) -> PathBuf {
        self.dir.join("hosts.toml")
    }

    /// `hmas run` of the scenario on host `host`, printing its loop figures.
    fn run(&self, pair: &Pair, host: &str) -> Result<Command> {
        let mut c = pair.command(host, &hmas()?);
        c.arg("run").arg(self.scenario());
        c.args(["--stats", "--wait", "block", "--cpus", "unpinned"]);
        c.args(["--timeout-ms", TIMEOUT_MS]).stdin(Stdio::null());
        Ok(c)
    }

    /// The loop latency of the run with every agent on host a.
    fn one_host(&self, pair: &Pair) -> Result<Percentiles> {
        loop_of(self.run(pair, "a")?.output(), "the run on one host")
    }

    /// The loop latency of the run with host b's agents there.
    fn two_hosts(&self, pair: &Pair) -> Result<Percentiles> {
        let on = |host: &str| -> Result<Command> {
            let mut c = self.run(pair, host)?;
            c.arg("--machines")
                .arg(self.machines())
                .args(["--host", host]);
            Ok(c)
        };
        let b = on("b")?
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()?;
        let a = loop_of(on("a")?.output(), "host a's part of the run on two hosts");
        let b_out = b.wait_with_output()?;
        if !b_out.status.success() {
            bail!(
                "host b's part of the run on two hosts failed ({}): {}",
                b_out.status,
                String::from_utf8_lossy(&b_out.stderr).trim()
            );
        }
        a
    }
}

/// This program, to run in the namespaces.
fn hmas() -> Result<PathBuf> {
    std::env::current_exe().context("cannot locate the hmas binary")
}

/// The loop figures `hmas run --stats` printed (its JSON line's `loop_us`), of `what`.
fn loop_of(o: std::io::Result<std::process::Output>, what: &str) -> Result<Percentiles> {
    let o = o.with_context(|| format!("cannot start {what}"))?;
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out.lines().rev().find(|l| l.contains("\"loop_us\""));
    match (o.status.success(), line) {
        (true, Some(line)) => {
            let v: serde_json::Value = serde_json::from_str(line)?;
            Ok(serde_json::from_value(v["loop_us"].clone())?)
        }
        _ => bail!(
            "{what} failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
    }
}

/// The zenoh round trip between the hosts: pong on host b, ping on host a.
fn floor(pair: &Pair) -> Result<Percentiles> {
    let endpoint = format!("tcp/{}:{PONG_PORT}", ADDRESSES[1]);
    let mut pong = pair.command("b", &hmas()?);
    let mut pong = pong.args(["bench-zenoh", "pong", &endpoint]).spawn()?;
    let mut ping = pair.command("a", &hmas()?);
    let ping = ping.args(["bench-zenoh", "ping", &endpoint]).output();
    // Pong would answer on until it has heard nothing for a while.
    let _ = pong.kill();
    let _ = pong.wait();
    let o = ping.context("cannot start the zenoh ping")?;
    if !o.status.success() {
        bail!(
            "the zenoh ping failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(serde_json::from_slice(&o.stdout)?)
}

/// `hmas bench-zenoh ping|pong ENDPOINT`: a side of the floor (pong listens, ping connects and
/// prints the round trips' percentiles as JSON).
pub fn zenoh(role: &str, endpoint: &str) -> Result<ExitCode> {
    use hmas_zenoh::{pingpong, Endpoints};
    let s = pingpong::Settings::default();
    let at = vec![endpoint.to_owned()];
    match role {
        "pong" => {
            let listen = Endpoints {
                listen: at,
                ..Endpoints::default()
            };
            pingpong::pong(listen, &s, Duration::from_secs(10))?;
        }
        "ping" => {
            let connect = Endpoints {
                connect: at,
                ..Endpoints::default()
            };
            let p = pingpong::ping(connect, &s, Duration::from_secs(30))?;
            println!("{}", serde_json::to_string(&p)?);
        }
        _ => bail!("bench-zenoh: `{role}`: expected ping or pong"),
    }
    Ok(ExitCode::SUCCESS)
}

/// The median over the rounds of `f` of each.
fn median(rounds: &[Round], f: impl Fn(&Round) -> f64) -> f64 {
    let mut v: Vec<f64> = rounds.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The report as a markdown table, a row per round, and what the medians say.
fn markdown(r: &Report) -> String {
    let mut s = format!(
        "{} agents ({} on host b), {} ticks a run, lockstep, --wait block, unpinned\n\n\
         | round | zenoh round trip p50 / p99 µs | one host loop p50 / p99 µs | two hosts loop p50 / p99 µs | two / one |\n\
         | --- | --- | --- | --- | --- |\n",
        r.agents, r.remote, r.ticks
    );
    for (i, x) in r.rounds.iter().enumerate() {
        let (f, one, two) = (&x.floor_rtt_us, &x.one_host_loop_us, &x.two_hosts_loop_us);
        s += &format!(
            "| {} | {:.0} / {:.0} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2}× |\n",
            i + 1,
            f.p50,
            f.p99,
            one.p50,
            one.p99,
            two.p50,
            two.p99,
            two.p50 / one.p50
        );
    }
    let one = median(&r.rounds, |x| x.one_host_loop_us.p50);
    let two = median(&r.rounds, |x| x.two_hosts_loop_us.p50);
    let rtt = median(&r.rounds, |x| x.floor_rtt_us.p50);
    s += &format!(
        "\nmedians of the rounds' p50: two hosts {:.2}× one host; two hosts − one host = {:.0} µs, \
         of which one zenoh round trip is {:.0} µs\n",
        two / one,
        two - one,
        rtt
    );
    s
}
