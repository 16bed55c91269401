//! `hmas replay verify`: vouches for a recording. It re-simulates the attached scenario,
//! encodes every tick with the writer's own encoder (the options the metadata records) and
//! compares, message by message and byte for byte, every deterministic channel — state,
//! metrics, events, scene — header fields included, so a changed value, a dropped or repeated
//! tick and a missing last state are all caught; external events (`hmas event`) are replayed at
//! the tick they were recorded at. It also holds the scenario attachment to the metadata's
//! text and SHA-256, the closing record `hmas.run` to the messages, and the summary's
//! statistics to the data. The first difference is named: channel, tick, field, both values.

use crate::dynamic::{first_difference, Decoder};
use crate::encode::{Encoded, Encoder, RecordOptions, Topic};
use crate::read::{decode, Contents, Recording, Stored};
use crate::schemas::*;
use crate::writer::{sha256_hex, RunLog};
use crate::{proto, Error, Result};
use hmas_model::automaton::Cause;
use hmas_model::{Model, Simulation};
use std::collections::{BTreeMap, VecDeque};

/// What a verified recording holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Verified {
    /// Messages compared bit for bit, per topic.
    pub compared: BTreeMap<String, u64>,
    /// Fault events (cause `fault`: what `hmas run`'s supervisor did), checked in their place
    /// but not re-simulated.
    pub faults: u64,
    /// The last tick the recording holds.
    pub last_tick: u64,
    /// The scenario's horizon in ticks.
    pub horizon: u64,
    /// Whether the recording stops before the run's end (a stopped run, a recovered file):
    /// then what it holds is verified, and nothing after it.
    pub partial: bool,
    /// Whether the run can be reproduced: not a real-time run, whose late controls were
    /// replaced by the wall clock. Then [`Verified::compared`] counts the messages whose ticks
    /// and times were checked in order, not re-simulated.
    pub reproducible: bool,
}

/// Checks `rec` as the module says; a difference is [`Error::Differs`].
pub fn verify(rec: &Recording) -> Result<Verified> {
    verify_with(rec, &|_| {})
}

/// [`verify`], calling `read` with the number of messages read so far, every 4096 messages:
/// it reads the file twice (its events first, then every message against the re-simulation),
/// so that number ends at twice the file's messages (a progress line's total).
pub fn verify_with(rec: &Recording, read: &dyn Fn(u64)) -> Result<Verified> {
    let seen = std::cell::Cell::new(0u64);
    let count = || {
        let n = seen.get() + 1;
        seen.set(n);
        if n.is_multiple_of(4096) {
            read(n);
        }
    };
    let mut external: BTreeMap<u64, Vec<String>> = BTreeMap::new();
    let contents = rec.scan(|m| {
        count();
        if m.channel.topic == TOPIC_EVENTS {
            let e: proto::Event = rec.decode(&m)?;
            if e.cause == "external" {
                external.entry(e.tick).or_default().push(e.event);
            }
        }
        Ok(())
    })?;
    let differs = |what: String| Error::Differs {
        path: rec.path().to_string(),
        what,
    };
    let text = rec.scenario_in(&contents)?;
    let opts = check_metadata(&contents, &text).map_err(differs)?;
    check_statistics(&contents).map_err(differs)?;
    let model = Model::load(&text, &format!("{} (attached {ATTACHMENT})", rec.path()))
        .map_err(|e| differs(e.to_string()))?;
    let name = contents.metadata(METADATA).and_then(|m| m.get("name"));
    if name != Some(&model.name) {
        return Err(differs(format!(
            "the metadata's name is {name:?}, the attached scenario's is {:?}",
            model.name
        )));
    }
    check_schemas(&contents).map_err(differs)?;
    let claimed = claimed_last_tick(&contents).map_err(differs)?;
    let mode = contents.metadata(METADATA).and_then(|m| m.get("mode"));
    if mode.is_some_and(|m| m == "realtime") {
        return in_order(rec, &contents, &model, &count).map_err(differs);
    }
    let mut expected = Expected::new(&model, &opts, external);
    let mut check = Check::default();
    rec.scan(|m| {
        count();
        check.message(&m, &mut expected).map_err(differs)
    })?;
    let partial = expected.check_end(claimed).map_err(differs)?;
    check_run_log(&contents, &check.log).map_err(differs)?;
    let last_tick = check
        .log
        .last_state()
        .ok_or_else(|| differs(format!("holds no message on {TOPIC_STATE}")))?;
    Ok(Verified {
        compared: check.compared,
        faults: check.faults,
        last_tick,
        horizon: model.ticks,
        partial,
        reproducible: true,
    })
}

/// A recording of a real-time run: its ticks and times in order on every channel, and the
/// closing record against the messages — what can be checked without re-simulating. `count`
/// is called for every message read.
fn in_order(
    rec: &Recording,
    contents: &Contents,
    model: &Model,
    count: &dyn Fn(),
) -> std::result::Result<Verified, String> {
    let mut log = RunLog::default();
    let mut last: BTreeMap<String, u64> = BTreeMap::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut faults = 0;
    rec.scan(|m| {
        count();
        log.observe_message(&m);
        let topic = &m.channel.topic;
        *counts.entry(topic.clone()).or_insert(0) += 1;
        if topic == TOPIC_EVENTS
            && decode::<proto::Event>(&m).is_ok_and(|e| e.cause == "fault")
        {
            faults += 1;
        }
        let tick = match topic.as_str() {
            TOPIC_LATENCY => decode::<proto::Latency>(&m).map(|l| l.tick).map_err(String::from),
            // The scene has no tick field: the tick of its log time.
            TOPIC_SCENE => Ok((m.header.log_time as f64 * 1e-9 / model.dt).round() as u64),
            _ => recorded_tick(&m).ok_or_else(|| format!("{topic}: a message without a tick")),
        };
        let check = tick.and_then(|tick| {
            let before = last.insert(topic.clone(), tick);
            let events = topic == TOPIC_EVENTS;
            if before.is_some_and(|b| if events { tick < b } else { tick <= b }) {
                return Err(format!(
                    "{topic}: tick {tick} follows tick {} (repeated or out of order)",
                    before.unwrap_or_default()
                ));
            }
            let want = crate::nanos(model.time(tick));
            if m.header.log_time != want || m.header.publish_time != want {
                return Err(format!(
                    "{topic}: tick {tick}: log time {} ns and publish time {} ns, expected {want} ns",
                    m.header.log_time, m.header.publish_time
                ));
            }
            Ok(())
        });
        check.map_err(|what| Error::Differs {
            path: rec.path().to_string(),
            what,
        })
    })
    .map_err(|e| match e {
        Error::Differs { what, .. } => what,
        e => e.to_string(),
    })?;
    check_run_log(contents, &log)?;
    let last_tick = log
        .last_state()
        .ok_or_else(|| format!("holds no message on {TOPIC_STATE}"))?;
    Ok(Verified {
        compared: counts,
        faults,
        last_tick,
        horizon: model.ticks,
        partial: last_tick < model.ticks,
        reproducible: false,
    })
}

/// The metadata record `hmas` against the attachment; what it says the recording was made
/// with.
fn check_metadata(contents: &Contents, text: &str) -> std::result::Result<RecordOptions, String> {
    let meta = contents
        .metadata(METADATA)
        .ok_or("has no metadata record `hmas`")?;
    let get = |key: &str| {
        meta.get(key)
            .ok_or_else(|| format!("the metadata record `hmas` has no `{key}`"))
    };
    if get("encoding")? != ENCODING {
        return Err(format!(
            "the metadata's encoding is {:?}; hmas writes {ENCODING:?}",
            get("encoding")?
        ));
    }
    let (stored, actual) = (get("scenario_sha256")?, sha256_hex(text));
    let in_metadata = get("scenario")?;
    if in_metadata != text {
        let which = if *stored == actual {
            "the metadata's scenario text was changed (the attachment matches scenario_sha256)"
        } else if *stored == sha256_hex(in_metadata) {
            "the attachment was changed (the metadata's text matches scenario_sha256)"
        } else {
            "neither matches scenario_sha256"
        };
        return Err(format!(
            "the metadata record `hmas` holds another scenario text than the attachment `{ATTACHMENT}`: {which}"
        ));
    }
    if *stored != actual {
        return Err(format!(
            "the metadata's scenario_sha256 is {stored}, the attachment's SHA-256 is {actual}"
        ));
    }
    let number = |key: &str| {
        get(key)?
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| format!("the metadata's `{key}` is not a positive number"))
    };
    let record_every = get("record_every")?
        .parse::<u64>()
        .ok()
        .filter(|&k| k >= 1)
        .ok_or("the metadata's `record_every` is not a whole number from 1")?;
    Ok(RecordOptions {
        record_every,
        scene_hz: number("scene_hz")?,
        ..RecordOptions::default()
    })
}

/// The summary's Statistics record against what the data section holds.
fn check_statistics(c: &Contents) -> std::result::Result<(), String> {
    let s = c
        .statistics
        .as_ref()
        .ok_or("the summary has no statistics record")?;
    let messages: u64 = c.counts.values().sum();
    let (start, end) = c.time_range.unwrap_or((0, 0));
    let pairs: [(&str, u64, u64); 8] = [
        ("message_count", s.message_count, messages),
        (
            "channel_count",
            s.channel_count.into(),
            c.channels.len() as u64,
        ),
        ("schema_count", s.schema_count.into(), c.schemas.into()),
        (
            "attachment_count",
            s.attachment_count.into(),
            c.attachments.len() as u64,
        ),
        (
            "metadata_count",
            s.metadata_count.into(),
            c.metadata.len() as u64,
        ),
        ("chunk_count", s.chunk_count.into(), c.chunks.into()),
        ("message_start_time", s.message_start_time, start),
        ("message_end_time", s.message_end_time, end),
    ];
    for (field, said, found) in pairs {
        if said != found {
            return Err(format!(
                "the summary's statistics say {field} = {said}; the data holds {found}"
            ));
        }
    }
    let counts = &c.counts;
    let said: BTreeMap<u16, u64> = s
        .channel_message_counts
        .iter()
        .filter(|(_, &n)| n > 0)
        .map(|(&k, &v)| (k, v))
        .collect();
    for id in said.keys().chain(counts.keys()) {
        let (s, n) = (said.get(id), counts.get(id));
        if s != n {
            return Err(format!(
                "the summary's statistics count {} messages on {}; the data holds {}",
                s.copied().unwrap_or(0),
                c.channels
                    .get(id)
                    .map_or("an unknown channel", |ch| &ch.topic),
                n.copied().unwrap_or(0)
            ));
        }
    }
    let topics: BTreeMap<u16, String> = c
        .channels
        .iter()
        .map(|(id, ch)| (*id, ch.topic.clone()))
        .collect();
    if topics != c.summary_channels {
        return Err("the summary's channel records differ from the data section's".into());
    }
    Ok(())
}

/// Every channel's schema record against the schema hmas writes on its topic.
fn check_schemas(contents: &Contents) -> std::result::Result<(), String> {
    for c in contents.channels.values() {
        let Some(want) = schema(&c.topic) else {
            return Err(format!("holds a channel hmas does not write: {}", c.topic));
        };
        if c.schema != want.name || c.schema_encoding != ENCODING {
            return Err(format!(
                "{}: the schema is {:?} ({}); hmas writes {:?} ({ENCODING})",
                c.topic, c.schema, c.schema_encoding, want.name
            ));
        }
        if c.schema_data != want.data[..] {
            return Err(format!(
                "{}: the schema's FileDescriptorSet differs from the one of {} this hmas writes",
                c.topic, want.name
            ));
        }
    }
    Ok(())
}

/// The last tick the closing record `hmas.run` says the recording holds.
fn claimed_last_tick(contents: &Contents) -> std::result::Result<u64, String> {
    let run = contents
        .metadata(RUN_METADATA)
        .ok_or("has no closing record `hmas.run`")?;
    match run.get("last_tick").map(String::as_str) {
        Some("none") => Err(format!(
            "holds no message on {TOPIC_STATE}: nothing to verify"
        )),
        t => t
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| "the closing record `hmas.run` has no whole-number last_tick".into()),
    }
}

/// The closing record `hmas.run` against the messages.
fn check_run_log(contents: &Contents, log: &RunLog) -> std::result::Result<(), String> {
    let mut said = contents
        .metadata(RUN_METADATA)
        .ok_or("has no closing record `hmas.run`")?
        .clone();
    said.remove("recovered");
    for (key, value) in log.metadata() {
        let stored = said.get(&key).map_or("(none)", String::as_str);
        if *stored != value {
            return Err(format!(
                "the closing record `hmas.run` says {key} = {stored:?}; the messages give {value:?}"
            ));
        }
    }
    Ok(())
}

/// One expected message: what the writer writes for the re-simulated tick.
struct Want {
    tick: u64,
    t_ns: u64,
    body: Vec<u8>,
}

/// The re-simulation, encoded with the writer's encoder into one queue per channel.
struct Expected<'m> {
    model: &'m Model,
    sim: Simulation<'m>,
    encoder: Encoder,
    scratch: Encoded,
    queues: BTreeMap<&'static str, VecDeque<Want>>,
    external: BTreeMap<u64, Vec<String>>,
    finished: bool,
}

impl<'m> Expected<'m> {
    fn new(model: &'m Model, opts: &RecordOptions, external: BTreeMap<u64, Vec<String>>) -> Self {
        Expected {
            model,
            sim: Simulation::new(model),
            encoder: Encoder::new(model, opts),
            scratch: Encoded::default(),
            queues: BTreeMap::new(),
            external,
            finished: false,
        }
    }

    /// Runs one more tick into the queues.
    fn step(&mut self) {
        let k = self.sim.tick();
        let mut returning: Vec<String> = (self.sim.mode().deferred.iter())
            .filter(|d| d.cause == Cause::External && d.retry <= k)
            .map(|d| d.event.clone())
            .collect();
        for label in self.external.remove(&k).unwrap_or_default() {
            // A deferred event comes back by itself at its retry: recorded again, not sent again.
            match returning.iter().position(|r| *r == label) {
                Some(i) => {
                    returning.remove(i);
                }
                None => self.sim.inject(&label),
            }
        }
        let last = self.sim.done();
        self.scratch.clear();
        let (encoder, scratch) = (&mut self.encoder, &mut self.scratch);
        self.sim.advance(&mut |v| encoder.tick(v, scratch));
        for (m, body) in self.scratch.iter() {
            self.queues
                .entry(topic(m.topic))
                .or_default()
                .push_back(Want {
                    tick: m.tick,
                    t_ns: m.t_ns,
                    body: body.to_vec(),
                });
        }
        self.finished |= last;
    }

    /// The next message the re-simulation writes on `topic`, if the run has one more.
    fn next(&mut self, topic: &'static str) -> Option<Want> {
        loop {
            if let Some(w) = self.queues.get_mut(topic).and_then(VecDeque::pop_front) {
                return Some(w);
            }
            if self.finished {
                return None;
            }
            self.step();
        }
    }

    /// After the last recorded message: nothing the re-simulation writes up to `last_tick`
    /// (the last tick the recording says it holds) may be missing. Returns whether the run goes
    /// on past it (the recording holds the first part of a run); runs the re-simulation no
    /// further than the tick after it.
    fn check_end(&mut self, last_tick: u64) -> std::result::Result<bool, String> {
        while !self.finished && self.sim.tick() <= last_tick {
            self.step();
        }
        for t in [TOPIC_STATE, TOPIC_METRICS, TOPIC_EVENTS, TOPIC_SCENE] {
            if let Some(w) = self.queues.get(t).and_then(|q| q.front()) {
                if w.tick <= last_tick {
                    return Err(format!(
                        "{t}: the message of tick {} is missing (the recording says it holds ticks up to {last_tick})",
                        w.tick
                    ));
                }
            }
        }
        Ok(!self.finished)
    }
}

/// The topic of a writer's channel.
fn topic(t: Topic) -> &'static str {
    match t {
        Topic::State => TOPIC_STATE,
        Topic::Metrics => TOPIC_METRICS,
        Topic::Events => TOPIC_EVENTS,
        Topic::Scene => TOPIC_SCENE,
        Topic::Latency => TOPIC_LATENCY,
    }
}

/// The comparison of the recorded messages, in file order.
#[derive(Default)]
struct Check {
    compared: BTreeMap<String, u64>,
    /// Fault events seen (`hmas run`'s supervisor; not re-simulated).
    faults: u64,
    latency_tick: Option<u64>,
    log: RunLog,
    decoder: Decoder,
}

impl Check {
    /// Compares recorded message `m` with the one the re-simulation writes next on its channel.
    fn message(&mut self, m: &Stored, expected: &mut Expected) -> std::result::Result<(), String> {
        let topic = m.channel.topic.as_str();
        self.log.observe_message(m);
        let t = match topic {
            TOPIC_STATE => TOPIC_STATE,
            TOPIC_METRICS => TOPIC_METRICS,
            TOPIC_EVENTS => TOPIC_EVENTS,
            TOPIC_SCENE => TOPIC_SCENE,
            TOPIC_LATENCY => return self.latency(m),
            other => return Err(format!("holds a channel hmas does not write: {other}")),
        };
        if t == TOPIC_EVENTS {
            let e: proto::Event = decode(m)?;
            if e.cause == "fault" {
                return self.fault(m, &e, expected.model);
            }
        }
        let faults = if t == TOPIC_EVENTS { self.faults } else { 0 };
        let n = self.compared.entry(t.to_string()).or_insert(0);
        let Some(want) = expected.next(t) else {
            return Err(format!(
                "{t}: message {} (log time {} ns) is past the end of the run",
                m.header.sequence, m.header.log_time
            ));
        };
        let tick = recorded_tick(m).unwrap_or(want.tick);
        if tick != want.tick && with_tick(m, want.tick).is_some_and(|b| b == want.body) {
            return Err(format!(
                "{t}: tick {}: field tick: recorded {tick}, re-simulated {}",
                want.tick, want.tick
            ));
        }
        if tick != want.tick {
            return Err(if tick > want.tick {
                format!("{t}: the message of tick {} is missing (the next one recorded is of tick {tick})", want.tick)
            } else {
                format!(
                    "{t}: a message of tick {tick} is repeated or out of order (tick {} was due)",
                    want.tick
                )
            });
        }
        if u64::from(m.header.sequence) != *n + faults {
            return Err(format!(
                "{t}: tick {tick}: the message's sequence number is {}, expected {}",
                m.header.sequence,
                *n + faults
            ));
        }
        let h = &m.header;
        if h.log_time != want.t_ns || h.publish_time != want.t_ns {
            return Err(format!(
                "{t}: tick {tick}: log time {} ns and publish time {} ns, expected {} ns",
                h.log_time, h.publish_time, want.t_ns
            ));
        }
        *n += 1;
        if m.data == want.body {
            return Ok(());
        }
        let (got, sim) = (
            self.decoder.decode(m.channel, m.data)?,
            self.decoder.decode(m.channel, &want.body)?,
        );
        Err(match first_difference(&got, &sim) {
            Some(d) => format!(
                "{t}: tick {tick}: field {}{}: recorded {}, re-simulated {}",
                d.path,
                agent(&d.path),
                d.left,
                d.right
            ),
            None => format!(
                "{t}: tick {tick}: the message's bytes differ from the re-simulation's, though every field is equal"
            ),
        })
    }

    /// A fault event: not re-simulated (the supervisor's, not the automaton's), but in its
    /// place in the sequence, at its tick's time, a tick the recording holds, noted.
    fn fault(
        &mut self,
        m: &Stored,
        e: &proto::Event,
        model: &Model,
    ) -> std::result::Result<(), String> {
        let seq = self.compared.get(TOPIC_EVENTS).copied().unwrap_or(0) + self.faults;
        let want = crate::nanos(model.time(e.tick));
        let problem = if u64::from(m.header.sequence) != seq {
            Some(format!(
                "its sequence number is {}, expected {seq}",
                m.header.sequence
            ))
        } else if m.header.log_time != want || m.header.publish_time != want {
            Some(format!(
                "log time {} ns and publish time {} ns, expected {want} ns",
                m.header.log_time, m.header.publish_time
            ))
        } else if self.log.last_state().is_none_or(|last| e.tick > last) {
            Some("it is not of a tick the recording holds a state of".to_string())
        } else if e.outcome != "noted" {
            Some(format!(
                "its outcome is {:?}, expected \"noted\"",
                e.outcome
            ))
        } else {
            None
        };
        if let Some(p) = problem {
            return Err(format!(
                "{TOPIC_EVENTS}: tick {}: fault event {:?}: {p}",
                e.tick, e.event
            ));
        }
        self.faults += 1;
        Ok(())
    }

    /// A latency message: not deterministic, but one per tick at most, in order.
    fn latency(&mut self, m: &Stored) -> std::result::Result<(), String> {
        let l: proto::Latency = decode(m)?;
        if m.header.log_time != m.header.publish_time {
            return Err(format!(
                "{TOPIC_LATENCY}: tick {}: log time {} ns but publish time {} ns",
                l.tick, m.header.log_time, m.header.publish_time
            ));
        }
        if self.latency_tick.is_some_and(|last| l.tick <= last) {
            return Err(format!(
                "{TOPIC_LATENCY}: tick {} follows tick {}",
                l.tick,
                self.latency_tick.unwrap_or_default()
            ));
        }
        self.latency_tick = Some(l.tick);
        Ok(())
    }
}

/// The tick a state, metrics or events message says it is of.
fn recorded_tick(m: &Stored) -> Option<u64> {
    match m.channel.topic.as_str() {
        TOPIC_STATE => decode::<proto::State>(m).ok().map(|s| s.tick),
        TOPIC_METRICS => decode::<proto::Metrics>(m).ok().map(|s| s.tick),
        TOPIC_EVENTS => decode::<proto::Event>(m).ok().map(|s| s.tick),
        _ => None,
    }
}

/// The body of `m` (a state, metrics or events message) with its tick set to `tick`.
fn with_tick(m: &Stored, tick: u64) -> Option<Vec<u8>> {
    use prost::Message;
    match m.channel.topic.as_str() {
        TOPIC_STATE => decode::<proto::State>(m)
            .ok()
            .map(|s| proto::State { tick, ..s }.encode_to_vec()),
        TOPIC_METRICS => decode::<proto::Metrics>(m)
            .ok()
            .map(|s| proto::Metrics { tick, ..s }.encode_to_vec()),
        TOPIC_EVENTS => decode::<proto::Event>(m)
            .ok()
            .map(|s| proto::Event { tick, ..s }.encode_to_vec()),
        _ => None,
    }
}

/// `" (agent N)"` for a path inside `agents[i]`, where the agents are numbered from 1.
fn agent(path: &str) -> String {
    path.strip_prefix("agents[")
        .and_then(|rest| rest.split(']').next())
        .and_then(|i| i.parse::<usize>().ok())
        .map_or(String::new(), |i| format!(" (agent {})", i + 1))
}
