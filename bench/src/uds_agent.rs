//! The agent side of the [`uds`](mod@crate::uds) baseline, run by the `hmas-uds-agent` binary:
//! connect to the plant's socket, say which agent it is (and which scenario it loaded), then
//! for every state frame compute `hmas_model::sim::agent_control` — the function the
//! simulator and the runtime's agents call — and write the control frame back, until a
//! state frame says stop.
//!
//! It lives in the library (the binary is a thin `main`) so the argument parsing and the
//! loop are tested like the rest.
//!
//! Usage: `hmas-uds-agent --socket PATH --scenario FILE --index I [--wait STRATEGY]
//! [--timeout-ms MS]`; `I` counts from 0; `--wait` takes the names of
//! [`WaitStrategy`] (default `block`), `--timeout-ms` bounds every wait (default 10000).

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

use hmas_bus::wait::WaitStrategy;
use hmas_model::sim::agent_control;
use hmas_model::Vec3;

use crate::wire::{
    configure, decode_state, encode_control, encode_hello, receive_all, send_frame, state_len,
    ControlFrame, Inbox, LinkError,
};

/// The usage line, printed with every argument error.
pub const USAGE: &str = "usage: hmas-uds-agent --socket PATH --scenario FILE --index I \
                         [--wait block|spin-then-block[:N]|yield|spin] [--timeout-ms MS]";

/// The arguments of `hmas-uds-agent`.
#[derive(Clone, Debug, PartialEq)]
pub struct Args {
    /// `--socket PATH`: the plant's listening socket.
    pub socket: PathBuf,
    /// `--scenario FILE`: the scenario file the plant runs.
    pub scenario: PathBuf,
    /// `--index I`: this agent's index, from 0.
    pub index: usize,
    /// `--wait STRATEGY` (default `block`).
    pub wait: WaitStrategy,
    /// `--timeout-ms MS` (default 10000): the longest any one wait lasts.
    pub timeout: Duration,
}

/// What [`parse`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum Parsed {
    /// Run with these.
    Run(Args),
    /// `--help`: print [`USAGE`] and exit 0.
    Help,
}

/// Parses the arguments (without the program name). Errors name the bad argument.
pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Parsed, String> {
    let (mut socket, mut scenario, mut index) = (None, None, None);
    let mut wait = WaitStrategy::Block;
    let mut timeout = Duration::from_secs(10);
    let mut it = args.into_iter();
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            return Ok(Parsed::Help);
        }
        let known = [
            "--socket",
            "--scenario",
            "--index",
            "--wait",
            "--timeout-ms",
        ];
        if !known.contains(&flag.as_str()) {
            return Err(format!(
                "unknown argument `{flag}`: expected one of {}",
                known.join(", ")
            ));
        }
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--socket" => socket = Some(PathBuf::from(value)),
            "--scenario" => scenario = Some(PathBuf::from(value)),
            "--index" => {
                index = Some(value.parse::<usize>().map_err(|_| {
                    format!("--index `{value}`: expected an agent index (0, 1, 2, …)")
                })?)
            }
            "--wait" => wait = value.parse().map_err(|e| format!("--wait: {e}"))?,
            _ => {
                let ms = value
                    .parse::<u64>()
                    .ok()
                    .filter(|&ms| ms > 0)
                    .ok_or_else(|| {
                        format!("--timeout-ms `{value}`: expected a positive whole number of ms")
                    })?;
                timeout = Duration::from_millis(ms);
            }
        }
    }
    Ok(Parsed::Run(Args {
        socket: socket.ok_or("--socket PATH is missing")?,
        scenario: scenario.ok_or("--scenario FILE is missing")?,
        index: index.ok_or("--index I is missing")?,
        wait,
        timeout,
    }))
}

/// Runs agent `args.index` until the plant says stop (`Ok`) or something fails (the reason).
pub fn run(args: &Args) -> Result<(), String> {
    let loaded = hmas_bus::process::load(&args.scenario).map_err(|e| e.to_string())?;
    let model = &loaded.model;
    let (n, i) = (model.agents(), args.index);
    if i >= n {
        return Err(format!(
            "--index {i}: the scenario {} has {n} agents (0 to {})",
            args.scenario.display(),
            n.saturating_sub(1)
        ));
    }
    let mut stream = UnixStream::connect(&args.socket)
        .map_err(|e| format!("--socket {}: cannot connect: {e}", args.socket.display()))?;
    let (wait, timeout) = (args.wait, args.timeout);
    let link = |e: LinkError| {
        format!(
            "agent-{i}: the plant's socket {}: {e}",
            args.socket.display()
        )
    };
    send_frame(
        &mut stream,
        &encode_hello(i as u64, &loaded.hash),
        false,
        wait,
        timeout,
    )
    .map_err(link)?;
    let nonblocking = configure(&stream, wait, timeout).map_err(|e| link(LinkError::Io(e)))?;
    let mut inbox = [Inbox::new(stream, state_len(n))];
    let mut x = vec![Vec3::zeros(); n];
    let (formations, couplings) = (model.formations.len(), model.coupling.matrices.len());
    loop {
        receive_all(&mut inbox, wait, timeout).map_err(|(_, e)| link(e))?;
        let h = decode_state(inbox[0].frame(), n, &mut x).map_err(|e| format!("agent-{i}: {e}"))?;
        inbox[0].reset();
        if h.stop() {
            return Ok(());
        }
        let (f, c) = (h.formation as usize, h.coupling as usize);
        if f >= formations || c >= couplings {
            return Err(format!(
                "agent-{i}: tick {}: formation {f} / coupling {c} out of range (the scenario has \
                 {formations} formations, {couplings} coupling matrices)",
                h.tick
            ));
        }
        let control = agent_control(model, i, &x, h.t, f, c);
        let frame = encode_control(&ControlFrame {
            tick: h.tick,
            agent: i as u64,
            control,
        });
        send_frame(&mut inbox[0].stream, &frame, nonblocking, wait, timeout).map_err(link)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn parses_and_names_bad_arguments() {
        let p = parse(args("--socket /s --scenario f.toml --index 2 --wait spin")).unwrap();
        assert_eq!(
            p,
            Parsed::Run(Args {
                socket: "/s".into(),
                scenario: "f.toml".into(),
                index: 2,
                wait: WaitStrategy::Spin,
                timeout: Duration::from_secs(10),
            })
        );
        assert_eq!(parse(args("--help")).unwrap(), Parsed::Help);
        for (bad, names) in [
            ("--socket /s --scenario f --index x", "--index `x`"),
            ("--socket /s --scenario f --index -1", "--index `-1`"),
            ("--socket /s --scenario f", "--index I is missing"),
            ("--scenario f --index 0", "--socket PATH is missing"),
            ("--socket /s --index 0", "--scenario FILE is missing"),
            ("--socket /s --scenario f --index 0 --wait busy", "--wait"),
            (
                "--socket /s --scenario f --index 0 --timeout-ms 0",
                "--timeout-ms `0`",
            ),
            ("--socket", "--socket needs a value"),
            ("--sockets /s", "unknown argument `--sockets`"),
        ] {
            let e = parse(args(bad)).unwrap_err();
            assert!(e.contains(names), "{bad}: {e}");
        }
    }
}
