//! Two hosts on one machine, for what crosses a network: two Linux network namespaces joined
//! by a veth pair (host a at [`ADDRESSES`]`[0]`, host b at `[1]`, `lo` up in both), and
//! commands run in a host's namespace and in a mount namespace of their own, with a private
//! tmpfs on `/dev/shm` and on `/tmp/hmas` (the base of every run's iceoryx2 files,
//! `hmas_plumbing::DEFAULT_BASE`): the hosts share nothing but the network, as two computers.
//! `hmas bench --hosts` and the tests of runs spanning machines stand on it. It needs root,
//! `ip` (iproute2), `unshare` and `mount` (util-linux).

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Host a's address and host b's, on the veth pair (a /24).
pub const ADDRESSES: [&str; 2] = ["10.77.0.1", "10.77.0.2"];

/// A namespace command that failed: what was run and what it said.
#[derive(Debug, thiserror::Error)]
#[error("ip {command}: {said}")]
pub struct NetnsError {
    command: String,
    said: String,
}

/// Why this machine cannot make the namespaces, if it cannot.
pub fn unsupported() -> Option<String> {
    if !nix::unistd::geteuid().is_root() {
        return Some("not running as root".to_owned());
    }
    for (tool, arg) in [
        ("ip", "-V"),
        ("unshare", "--version"),
        ("mount", "--version"),
    ] {
        let ran = Command::new(tool)
            .arg(arg)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if let Err(e) = ran {
            return Some(format!("`{tool}` cannot be run ({e})"));
        }
    }
    None
}

/// Runs `ip ARGS…`.
fn ip(args: &[&str]) -> Result<(), NetnsError> {
    let failed = |said: String| NetnsError {
        command: args.join(" "),
        said,
    };
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| failed(e.to_string()))?;
    match o.status.success() {
        true => Ok(()),
        false => Err(failed(String::from_utf8_lossy(&o.stderr).trim().to_owned())),
    }
}

/// The processes in network namespace `ns` (`ip netns pids`; none if it is not there).
fn pids_in(ns: &str) -> Vec<Pid> {
    Command::new("ip")
        .args(["netns", "pids", ns])
        .stderr(Stdio::null())
        .output()
        .map(|o| {
            String::from_utf8_lossy(&o.stdout)
                .split_whitespace()
                .filter_map(|p| p.parse().ok())
                .map(Pid::from_raw)
                .collect()
        })
        .unwrap_or_default()
}

/// The name the kernel gives process `pid` (`/proc/PID/comm`: its executable's file name; empty
/// if it is gone).
pub fn comm(pid: Pid) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .unwrap_or_default()
        .trim_end()
        .to_owned()
}

/// The two hosts' namespaces, a and b. Dropped, it kills every process left in them and
/// deletes them.
pub struct Pair {
    /// Host a's namespace and host b's, named after the maker's tag and pid: pairs made at
    /// once never meet (each has a network of its own, so all use the same addresses).
    names: [String; 2],
}

impl Pair {
    /// Makes the namespaces of `tag`: the veth pair, the addresses, `lo` and the veth up.
    pub fn new(tag: &str) -> Result<Pair, NetnsError> {
        let pid = std::process::id();
        let pair = Pair {
            names: [format!("hmas-{tag}-{pid}-a"), format!("hmas-{tag}-{pid}-b")],
        };
        // From here on a failure drops `pair`, which deletes what was made.
        let [a, b] = &pair.names;
        for ns in [a, b] {
            ip(&["netns", "add", ns])?;
            // Loopback: a host's own processes may talk to each other over 127.0.0.1.
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        // Made in a, its peer in b: the short fixed names never meet those of the root
        // namespace or of another pair.
        ip(&[
            "-n", a, "link", "add", "veth-a", "type", "veth", "peer", "name", "veth-b", "netns", b,
        ])?;
        for (ns, dev, addr) in [(a, "veth-a", ADDRESSES[0]), (b, "veth-b", ADDRESSES[1])] {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
        }
        Ok(pair)
    }

    /// The namespace of host `host` (`a` or `b`).
    pub fn ns(&self, host: &str) -> &str {
        match host {
            "a" => &self.names[0],
            _ => &self.names[1],
        }
    }

    /// `program` to run on host `host`: in its network namespace, in a mount namespace of its
    /// own with a private tmpfs on `/dev/shm` and on `/tmp/hmas`. `ip netns exec`, `unshare`
    /// and `sh` exec in turn, so the child's pid is the program's.
    pub fn command(&self, host: &str, program: &Path) -> Command {
        // `--propagation private` keeps the mounts from reaching the root namespace where `/`
        // is a shared mount (systemd's default).
        let private = "mkdir -p /tmp/hmas && mount -t tmpfs -o mode=1777 hmas-shm /dev/shm \
                       && mount -t tmpfs -o mode=1777 hmas-tmp /tmp/hmas && exec \"$@\"";
        let mut c = Command::new("ip");
        c.args(["netns", "exec", self.ns(host), "unshare", "--mount"])
            .args(["--propagation", "private", "sh", "-c", private, "sh"])
            .arg(program);
        c
    }

    /// The processes running on host `host`.
    pub fn pids(&self, host: &str) -> Vec<Pid> {
        pids_in(self.ns(host))
    }

    /// What is left running on either host: `PID NAME` of each process.
    pub fn left(&self) -> Vec<String> {
        let all = self.names.iter().flat_map(|ns| pids_in(ns));
        all.map(|p| format!("{p} {}", comm(p))).collect()
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        for ns in &self.names {
            // A namespace with processes in it outlives its name: kill them first, again while
            // any is left (one may have started another meanwhile, or not have died yet).
            for _ in 0..100 {
                let left = pids_in(ns);
                if left.is_empty() {
                    break;
                }
                for p in left {
                    let _ = kill(p, Signal::SIGKILL);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = Command::new("ip")
                .args(["netns", "delete", ns])
                .stderr(Stdio::null())
                .status();
        }
    }
}
