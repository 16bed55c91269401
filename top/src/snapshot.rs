//! One look at a live run: the figures the run leaves in its directory (the plant's of its
//! last second, the supervisor's of every process: `hmas_plumbing::live`) joined with what
//! the kernel says of each process (CPU, memory), into one table a row a process.

use anyhow::{bail, Result};
use hmas_plumbing::live::{self, PlantLive, Processes, Spread};
use hmas_plumbing::RunDir;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// One process of the run as `hmas top` shows it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Row {
    /// Its name in the run (`plant`, `agent-2`, `agents-0-3`, `recorder`, …).
    pub name: String,
    /// Its role: plant, coordinator, agent, recorder, or the name.
    pub role: String,
    /// Its pid (0: not known yet).
    pub pid: u32,
    /// Its share of one CPU since the last look, % (none on the first look).
    pub cpu_percent: Option<f64>,
    /// Its resident memory, MiB.
    pub rss_mib: Option<f64>,
    /// The last tick it said it finished.
    pub tick: u64,
    /// What it said it was doing (`working`, `waiting`, `done`, `starting`).
    pub phase: String,
    /// How long ago it last beat, ms.
    pub beat_age_ms: f64,
    /// `ok`, or the fault the supervisor acts on.
    pub state: String,
    /// Whether it is an agent from outside.
    pub external: bool,
    /// The plant: its loop (State(k) out → every Control(k) in) over the last second, µs.
    pub loop_us: Option<Spread>,
    /// An agent host: State(k) in → Control(k) out, over the last second, µs.
    pub reply_us: Option<Spread>,
    /// An agent host: State(k) out → the host has it, over the last second, µs.
    pub wake_us: Option<Spread>,
    /// The plant: late ticks; an agent host: its controls missed (since the start).
    pub late_or_missed: Option<u32>,
    /// Ticks this process is behind the plant (the recorder: what its buffer holds).
    pub behind: u64,
}

/// A live run at one moment.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Snapshot {
    /// The run's id.
    pub run: String,
    /// Its scenario file, mode and link, as its info file says.
    pub scenario: Option<String>,
    /// `lockstep` or `realtime`.
    pub mode: Option<String>,
    /// The link.
    pub link: Option<String>,
    /// The plant's tick (its last beat), the horizon, and the simulated time.
    pub tick: u64,
    /// The horizon.
    pub ticks: u64,
    /// The simulated time of `tick`, s.
    pub t: f64,
    /// Ticks per second over the plant's last second.
    pub ticks_per_s: f64,
    /// The formation and coupling in force.
    pub formation: String,
    /// The coupling in force.
    pub coupling: String,
    /// Late ticks, missed controls and rejected controls since the start.
    pub late: u32,
    /// Missed controls since the start.
    pub missed: u32,
    /// Rejected controls since the start.
    pub rejected: u32,
    /// Formation changes since the start (the events the automaton took).
    pub events: u32,
    /// Every process.
    pub processes: Vec<Row>,
}

/// Takes snapshots of one run, remembering each process's CPU time between looks.
#[derive(Debug)]
pub struct Sampler {
    id: String,
    dir: RunDir,
    /// Per pid: its CPU time (clock ticks) and when it was read.
    cpu: BTreeMap<u32, (u64, Instant)>,
    /// Clock ticks per second (`sysconf(_SC_CLK_TCK)`).
    hz: f64,
}

impl Sampler {
    /// A sampler of run `id` under `base`: an error naming the run when it is not there.
    pub fn open(base: &Path, id: &str) -> Result<Self> {
        let dir = RunDir::new(base.join(id));
        if !dir.root().is_dir() {
            bail!("no run {id} under {}", base.display());
        }
        Ok(Self {
            id: id.to_owned(),
            dir,
            cpu: BTreeMap::new(),
            hz: clock_ticks(),
        })
    }

    /// Whether the run is still there.
    pub fn live(&self) -> bool {
        self.dir.root().is_dir()
    }

    /// The run now.
    pub fn sample(&mut self) -> Snapshot {
        let info = self.dir.info();
        let plant: Option<PlantLive> = live::read(&self.dir, live::PLANT);
        let procs: Processes = live::read(&self.dir, live::PROCESSES).unwrap_or_default();
        let plant_tick = procs
            .processes
            .iter()
            .find(|p| p.name == "plant")
            .map_or(0, |p| p.tick);
        let processes = procs
            .processes
            .iter()
            .map(|p| {
                let mut row = Row {
                    name: p.name.clone(),
                    role: role(&p.name),
                    pid: p.pid,
                    cpu_percent: self.cpu_percent(p.pid),
                    rss_mib: rss_mib(p.pid),
                    tick: p.tick,
                    phase: p.phase.clone(),
                    beat_age_ms: p.beat_age_ms,
                    state: p.state.clone(),
                    external: p.external,
                    behind: plant_tick.saturating_sub(p.tick),
                    ..Row::default()
                };
                if let Some(plant) = &plant {
                    plant_figures(&mut row, plant);
                }
                row
            })
            .collect();
        let p = plant.unwrap_or_default();
        let tick = plant_tick.max(p.tick);
        Snapshot {
            run: self.id.clone(),
            scenario: info.scenario,
            mode: info.mode,
            link: info.link,
            tick,
            ticks: p.ticks,
            t: tick as f64 * p.dt,
            ticks_per_s: p.ticks_per_s,
            formation: p.formation,
            coupling: p.coupling,
            late: p.late,
            missed: p.missed,
            rejected: p.rejected,
            events: p.events,
            processes,
        }
    }

    /// Process `pid`'s share of a CPU since the last look at it, %.
    fn cpu_percent(&mut self, pid: u32) -> Option<f64> {
        let now = (cpu_ticks(pid)?, Instant::now());
        let before = self.cpu.insert(pid, now)?;
        let wall = now.1.duration_since(before.1).as_secs_f64();
        let ran = now.0.saturating_sub(before.0) as f64 / self.hz;
        (wall > 0.0).then(|| 100.0 * ran / wall)
    }
}

/// The role of process `name`.
fn role(name: &str) -> String {
    match name {
        n if n.starts_with("agent") => "agent".into(),
        n => n.split('-').next().unwrap_or(n).into(),
    }
}

/// The agents process `name` hosts (`agent-2`, `agents-0-3`).
fn agents_of(name: &str) -> Option<std::ops::Range<usize>> {
    let range = name
        .strip_prefix("agents-")
        .or_else(|| name.strip_prefix("agent-"))?;
    hmas_runtime::agent::parse_range(range).ok()
}

/// Fills in what the plant measured of process `row`: its loop, or its agents' replies.
fn plant_figures(row: &mut Row, plant: &PlantLive) {
    if row.name == "plant" {
        row.loop_us = Some(plant.loop_us);
        row.late_or_missed = Some(plant.late);
        return;
    }
    let Some(range) = agents_of(&row.name) else {
        return;
    };
    let agents = plant.agents.get(range.clone()).unwrap_or_default();
    // A host sends its agents' controls at once: each one's times are the host's.
    if let Some(first) = agents.iter().find(|a| a.controls > 0) {
        row.reply_us = Some(first.reply_us);
        row.wake_us = Some(first.wake_us);
    }
    row.late_or_missed = Some(agents.iter().map(|a| a.missed).sum());
}

/// Clock ticks per second, as `/proc/<pid>/stat` counts CPU time.
fn clock_ticks() -> f64 {
    nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
        .ok()
        .flatten()
        .map_or(100.0, |t| t as f64)
}

/// Process `pid`'s CPU time, user and system, in clock ticks.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command may hold spaces and parentheses: the fields start after the last `)`.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let (utime, stime) = (fields.get(11)?, fields.get(12)?);
    Some(utime.parse::<u64>().ok()? + stime.parse::<u64>().ok()?)
}

/// Process `pid`'s resident memory, MiB.
fn rss_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_process_names_its_agents() {
        assert_eq!(agents_of("agent-2"), Some(2..3));
        assert_eq!(agents_of("agents-0-3"), Some(0..4));
        assert_eq!(agents_of("plant"), None);
        assert_eq!(role("agents-0-3"), "agent");
        assert_eq!(role("recorder"), "recorder");
    }

    #[test]
    fn this_process_has_cpu_time_and_memory() {
        let me = std::process::id();
        assert!(cpu_ticks(me).is_some());
        assert!(rss_mib(me).is_some_and(|m| m > 0.0));
    }
}
