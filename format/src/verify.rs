//! `hmas replay verify`: vouches for a recording. It re-simulates the attached scenario,
//! encodes every tick with the writer's own encoder (the options the metadata records) and
//! compares, message by message and byte for byte, every deterministic channel — state,
//! metrics, events, scene — header fields included, so a changed value, a dropped or repeated
//! tick and a missing last state are all caught; external events (`hmas event`) are replayed at
//! the tick they were recorded at. It also holds the scenario attachment to the metadata's
//! text and SHA-256, the closing record `hmas.run` to the messages, and the summary's
//! statistics to the data. The first difference is named: channel, tick, field, both values.
//! A run with external agents (`hmas.external`, [`crate::external`]) is re-simulated with
//! their recorded controls as its inputs, and those controls are held against the paper's law
//! for information ([`ExternalAgent`]).

mod difference;
mod external;

pub use difference::{Difference, Edited, FaultProblem};
pub use external::{AgainstLaw, ExternalAgent};

use crate::dynamic::{first_difference, Decoder, FieldDifference};
use crate::encode::{Encoded, Encoder, RecordOptions, Topic};
use crate::external::{declared, Declared, Malformed};
use crate::read::{decode, Contents, Recording, Stored};
use crate::schemas::*;
use crate::writer::{sha256_hex, RunLog};
use crate::{proto, Error, Result};
use external::Inputs;
use hmas_model::automaton::Cause;
use hmas_model::{Model, Simulation};
use std::collections::{BTreeMap, VecDeque};

/// What a verified recording holds.
#[derive(Clone, Debug, PartialEq)]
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
    /// replaced by the wall clock, nor a decimated run with external agents. Then
    /// [`Verified::compared`] counts the messages whose ticks and times were checked in
    /// order, not re-simulated.
    pub reproducible: bool,
    /// Why the run was not re-simulated, when it was not ([`Verified::reproducible`] false).
    pub unreproduced: Option<Unreproduced>,
    /// The agents that were processes of the user's own (`hmas.external`), by index: their
    /// recorded controls were the re-simulation's inputs, and are held against the paper's
    /// law (when the run was re-simulated).
    pub external: Vec<ExternalAgent>,
    /// The ticks of a real-time run the recorder recorded as dropped (first, last), each
    /// range checked to be missing, and every tick missing checked to be in one.
    pub dropped: Vec<(u64, u64)>,
}

/// Why a recording was checked tick by tick in order rather than re-simulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unreproduced {
    /// A real-time run: late controls were replaced by the agents' previous ones.
    Realtime,
    /// A run with external agents that records one state in `every` (`--record-every`):
    /// their controls of the ticks between, the re-simulation's inputs, are not in it.
    Decimated {
        /// The metadata's `record_every`.
        every: u64,
    },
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
    let differs = |what: Difference| differs_in(rec, what);
    let text = rec.scenario_in(&contents)?;
    let opts = check_metadata(&contents, &text).map_err(differs)?;
    check_statistics(&contents).map_err(differs)?;
    let model = Model::load(&text, &format!("{} (attached {ATTACHMENT})", rec.path()))
        .map_err(|e| differs(e.into()))?;
    let name = contents.metadata(METADATA).and_then(|m| m.get("name"));
    if name != Some(&model.name) {
        return Err(differs(Difference::Name {
            metadata: name.cloned(),
            scenario: model.name.clone(),
        }));
    }
    check_schemas(&contents).map_err(differs)?;
    let claimed = claimed_last_tick(&contents).map_err(differs)?;
    let outside = external_agents(&contents, &model).map_err(differs)?;
    if let Some(why) = unreproduced(&contents, &opts, &outside) {
        let mut v = in_order(rec, &contents, &model, &count)?;
        v.unreproduced = Some(why);
        v.external = (outside.into_iter())
            .map(|declared| ExternalAgent {
                declared,
                law: None,
            })
            .collect();
        return Ok(v);
    }
    let mut expected = Expected::new(&model, &opts, external, Inputs::new(&outside));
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
        .ok_or_else(|| differs(Difference::NoState))?;
    Ok(Verified {
        compared: check.compared,
        faults: check.faults,
        last_tick,
        horizon: model.ticks,
        partial,
        reproducible: true,
        unreproduced: None,
        external: expected.inputs.finish(outside),
        dropped: Vec::new(),
    })
}

/// Why a recording made with `opts`, whose external agents are `outside`, cannot be
/// re-simulated, if it cannot: a real-time run, or a decimated one whose external agents'
/// controls of the ticks between its states are not in it.
fn unreproduced(
    contents: &Contents,
    opts: &RecordOptions,
    outside: &[Declared],
) -> Option<Unreproduced> {
    let mode = contents.metadata(METADATA).and_then(|m| m.get("mode"));
    if mode.is_some_and(|m| m == "realtime") {
        return Some(Unreproduced::Realtime);
    }
    let every = opts.record_every;
    (every > 1 && !outside.is_empty()).then_some(Unreproduced::Decimated { every })
}

/// The agents the metadata record `hmas.external` declares (none without one).
fn external_agents(
    contents: &Contents,
    model: &Model,
) -> std::result::Result<Vec<Declared>, Difference> {
    let mut records = contents
        .metadata
        .iter()
        .filter(|(name, _)| name == EXTERNAL_METADATA);
    match (records.next(), records.count()) {
        (None, _) => Ok(Vec::new()),
        (Some((_, record)), 0) => Ok(declared(record, model.agents())?),
        (Some(_), more) => Err(Malformed::Repeated { count: more + 1 }.into()),
    }
}

/// `what`, found in `rec`.
fn differs_in(rec: &Recording, what: Difference) -> Error {
    Error::Differs {
        path: rec.path().to_string(),
        what: Box::new(what),
    }
}

/// A recording of a real-time run: its ticks and times in order on every channel, and the
/// closing record against the messages — what can be checked without re-simulating. `count`
/// is called for every message read.
fn in_order(
    rec: &Recording,
    contents: &Contents,
    model: &Model,
    count: &dyn Fn(),
) -> Result<Verified> {
    let mut log = RunLog::default();
    let mut last: BTreeMap<String, u64> = BTreeMap::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut faults = 0;
    let mut gaps = Gaps::default();
    rec.scan(|m| {
        count();
        log.observe_message(&m);
        let topic = &m.channel.topic;
        *counts.entry(topic.clone()).or_insert(0) += 1;
        if topic == TOPIC_EVENTS {
            if let Some(e) = decode::<proto::Event>(&m)
                .ok()
                .filter(|e| e.cause == "fault")
            {
                faults += 1;
                gaps.event(&e);
            }
        }
        in_place(&m, model, &mut last).map_err(|what| differs_in(rec, what))?;
        if topic == TOPIC_METRICS {
            gaps.tick(recorded_tick(&m).unwrap_or_default());
        }
        Ok(())
    })?;
    let dropped = gaps.accounted().map_err(|what| differs_in(rec, what))?;
    check_run_log(contents, &log).map_err(|what| differs_in(rec, what))?;
    let last_tick = log
        .last_state()
        .ok_or_else(|| differs_in(rec, Difference::NoState))?;
    Ok(Verified {
        compared: counts,
        faults,
        last_tick,
        horizon: model.ticks,
        partial: last_tick < model.ticks,
        reproducible: false,
        unreproduced: Some(Unreproduced::Realtime),
        external: Vec::new(),
        dropped,
    })
}

/// The ticks a real-time recording lacks on `/hmas/metrics` (which holds every tick, whatever
/// `--record-every` is), against the ranges its `dropped` events say the recorder lost.
#[derive(Default)]
struct Gaps {
    /// The next tick expected.
    next: u64,
    /// The ranges missing, in order.
    missing: Vec<(u64, u64)>,
    /// The ranges recorded as dropped.
    dropped: Vec<(u64, u64)>,
}

impl Gaps {
    /// A metrics message of `tick` (ticks come in order: [`in_place`] holds that).
    fn tick(&mut self, tick: u64) {
        if tick > self.next {
            self.missing.push((self.next, tick - 1));
        }
        self.next = tick + 1;
    }

    /// A fault event: a `dropped` one names its ticks.
    fn event(&mut self, e: &proto::Event) {
        if e.event == crate::DROPPED {
            self.dropped.extend(crate::dropped_range(&e.reason));
        }
    }

    /// The ranges dropped, when every range missing is recorded as dropped and every range
    /// recorded as dropped is missing.
    fn accounted(self) -> std::result::Result<Vec<(u64, u64)>, Difference> {
        let topic = || TOPIC_METRICS.to_owned();
        if let Some(&(first, last)) = self.missing.iter().find(|m| !self.dropped.contains(m)) {
            return Err(Difference::Lacking {
                topic: topic(),
                first,
                last,
            });
        }
        if let Some(&(first, last)) = self.dropped.iter().find(|d| !self.missing.contains(d)) {
            // A range dropped that is not missing whole: some tick of it is there.
            let tick = (first..=last)
                .find(|k| !self.missing.iter().any(|(a, b)| (a..=b).contains(&k)))
                .unwrap_or(first);
            return Err(Difference::NotDropped {
                topic: topic(),
                first,
                last,
                tick,
            });
        }
        Ok(self.dropped)
    }
}

/// Message `m` of a real-time run after the ticks in `last` (the last one of each topic): of a
/// later tick (events: not an earlier one), at its tick's time.
fn in_place(
    m: &Stored,
    model: &Model,
    last: &mut BTreeMap<String, u64>,
) -> std::result::Result<(), Difference> {
    let topic = &m.channel.topic;
    let tick = match topic.as_str() {
        TOPIC_LATENCY => decode::<proto::Latency>(m).map(|l| l.tick)?,
        // The scene has no tick field: the tick of its log time.
        TOPIC_SCENE => (m.header.log_time as f64 * 1e-9 / model.dt).round() as u64,
        _ => recorded_tick(m).ok_or_else(|| Difference::NoTick {
            topic: topic.clone(),
        })?,
    };
    let before = last.insert(topic.clone(), tick);
    let events = topic == TOPIC_EVENTS;
    if before.is_some_and(|b| if events { tick < b } else { tick <= b }) {
        return Err(Difference::OutOfOrder {
            topic: topic.clone(),
            tick,
            after: before.unwrap_or_default(),
        });
    }
    let want = crate::nanos(model.time(tick));
    if m.header.log_time != want || m.header.publish_time != want {
        return Err(Difference::Times {
            topic: topic.clone(),
            tick,
            log_time: m.header.log_time,
            publish_time: m.header.publish_time,
            expected: want,
        });
    }
    Ok(())
}

/// The metadata record `hmas` against the attachment; what it says the recording was made
/// with.
fn check_metadata(
    contents: &Contents,
    text: &str,
) -> std::result::Result<RecordOptions, Difference> {
    let meta = contents.metadata(METADATA).ok_or(Difference::NoMetadata)?;
    let get = |key: &str| {
        meta.get(key).ok_or_else(|| Difference::NoMetadataKey {
            key: key.to_owned(),
        })
    };
    if get("encoding")? != ENCODING {
        return Err(Difference::Encoding {
            found: get("encoding")?.clone(),
        });
    }
    let (stored, actual) = (get("scenario_sha256")?, sha256_hex(text));
    let in_metadata = get("scenario")?;
    if in_metadata != text {
        let which = if *stored == actual {
            Edited::Metadata
        } else if *stored == sha256_hex(in_metadata) {
            Edited::Attachment
        } else {
            Edited::Both
        };
        return Err(Difference::ScenarioText { which });
    }
    if *stored != actual {
        return Err(Difference::Sha256 {
            metadata: stored.clone(),
            attachment: actual,
        });
    }
    let number = |key: &str| {
        get(key)?
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| Difference::NotPositive {
                key: key.to_owned(),
            })
    };
    let record_every = get("record_every")?
        .parse::<u64>()
        .ok()
        .filter(|&k| k >= 1)
        .ok_or(Difference::RecordEvery)?;
    Ok(RecordOptions {
        record_every,
        scene_hz: number("scene_hz")?,
        ..RecordOptions::default()
    })
}

/// The summary's Statistics record against what the data section holds.
fn check_statistics(c: &Contents) -> std::result::Result<(), Difference> {
    let s = c.statistics.as_ref().ok_or(Difference::NoStatistics)?;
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
            return Err(Difference::Statistic { field, said, found });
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
            return Err(Difference::ChannelCount {
                topic: c.channels.get(id).map(|ch| ch.topic.clone()),
                said: s.copied().unwrap_or(0),
                found: n.copied().unwrap_or(0),
            });
        }
    }
    let topics: BTreeMap<u16, String> = c
        .channels
        .iter()
        .map(|(id, ch)| (*id, ch.topic.clone()))
        .collect();
    if topics != c.summary_channels {
        return Err(Difference::SummaryChannels);
    }
    Ok(())
}

/// Every channel's schema record against the schema hmas writes on its topic.
fn check_schemas(contents: &Contents) -> std::result::Result<(), Difference> {
    for c in contents.channels.values() {
        let topic = || c.topic.clone();
        let Some(want) = schema(&c.topic) else {
            return Err(Difference::Foreign { topic: topic() });
        };
        if c.schema != want.name || c.schema_encoding != ENCODING {
            return Err(Difference::Schema {
                topic: topic(),
                schema: c.schema.clone(),
                encoding: c.schema_encoding.clone(),
                expected: want.name,
            });
        }
        if c.schema_data != want.data[..] {
            return Err(Difference::Descriptors {
                topic: topic(),
                schema: want.name,
            });
        }
    }
    Ok(())
}

/// The last tick the closing record `hmas.run` says the recording holds.
fn claimed_last_tick(contents: &Contents) -> std::result::Result<u64, Difference> {
    let run = contents
        .metadata(RUN_METADATA)
        .ok_or(Difference::NoRunRecord)?;
    match run.get("last_tick").map(String::as_str) {
        Some("none") => Err(Difference::NothingToVerify),
        t => t.and_then(|t| t.parse().ok()).ok_or(Difference::NoLastTick),
    }
}

/// The keys of the closing record that a recording of an older hmas lacks.
const OLDER_WITHOUT: [&str; 5] = [
    "min_clearance",
    "min_clearance_tick",
    "min_separation",
    "min_separation_tick",
    "dropped",
];

/// The closing record `hmas.run` against the messages.
fn check_run_log(contents: &Contents, log: &RunLog) -> std::result::Result<(), Difference> {
    let mut said = contents
        .metadata(RUN_METADATA)
        .ok_or(Difference::NoRunRecord)?
        .clone();
    said.remove("recovered");
    for (key, value) in log.metadata() {
        let stored = said.remove(&key);
        // The run's least clearance and separation and its drops came with hmas 0.3: an older
        // file has none.
        if stored.is_none() && OLDER_WITHOUT.contains(&key.as_str()) {
            continue;
        }
        if stored.as_deref().unwrap_or("(none)") != value {
            return Err(Difference::RunRecord {
                key,
                stored,
                messages: value,
            });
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
    /// The external agents' recorded controls, the re-simulation's inputs.
    inputs: Inputs,
    finished: bool,
}

impl<'m> Expected<'m> {
    fn new(
        model: &'m Model,
        opts: &RecordOptions,
        external: BTreeMap<u64, Vec<String>>,
        inputs: Inputs,
    ) -> Self {
        Expected {
            model,
            sim: Simulation::new(model),
            encoder: Encoder::new(model, opts),
            scratch: Encoded::default(),
            queues: BTreeMap::new(),
            external,
            inputs,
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
        self.inputs.apply(&mut self.sim);
        let last = self.sim.done();
        self.scratch.clear();
        let (encoder, scratch) = (&mut self.encoder, &mut self.scratch);
        let (inputs, model) = (&mut self.inputs, self.model);
        self.sim.advance(&mut |v| {
            encoder.tick(v, scratch);
            inputs.observe(model, v);
        });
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
    fn check_end(&mut self, last_tick: u64) -> std::result::Result<bool, Difference> {
        while !self.finished && self.sim.tick() <= last_tick {
            self.step();
        }
        for t in [TOPIC_STATE, TOPIC_METRICS, TOPIC_EVENTS, TOPIC_SCENE] {
            if let Some(w) = self.queues.get(t).and_then(|q| q.front()) {
                if w.tick <= last_tick {
                    return Err(Difference::MissingAtEnd {
                        topic: t.to_owned(),
                        tick: w.tick,
                        last_tick,
                    });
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
    fn message(
        &mut self,
        m: &Stored,
        expected: &mut Expected,
    ) -> std::result::Result<(), Difference> {
        let topic = m.channel.topic.as_str();
        self.log.observe_message(m);
        let t = match topic {
            TOPIC_STATE => TOPIC_STATE,
            TOPIC_METRICS => TOPIC_METRICS,
            TOPIC_EVENTS => TOPIC_EVENTS,
            TOPIC_SCENE => TOPIC_SCENE,
            TOPIC_LATENCY => return self.latency(m),
            other => {
                let topic = other.to_owned();
                return Err(Difference::Foreign { topic });
            }
        };
        if t == TOPIC_EVENTS {
            let e: proto::Event = decode(m)?;
            if e.cause == "fault" {
                return self.fault(m, &e, expected.model);
            }
        }
        if t == TOPIC_STATE && expected.inputs.any() {
            // One that does not decode gives no inputs, and is named below as differing.
            if let Ok(s) = decode(m) {
                expected.inputs.state(expected.model, &s);
            }
        }
        let faults = if t == TOPIC_EVENTS { self.faults } else { 0 };
        let n = self.compared.entry(t.to_string()).or_insert(0);
        let Some(want) = expected.next(t) else {
            return Err(Difference::PastEnd {
                topic: t.to_owned(),
                sequence: m.header.sequence,
                log_time: m.header.log_time,
            });
        };
        in_its_place(t, m, &want, *n + faults)?;
        *n += 1;
        if m.data == want.body {
            return Ok(());
        }
        let (got, sim) = (
            self.decoder.decode(m.channel, m.data)?,
            self.decoder.decode(m.channel, &want.body)?,
        );
        let (topic, tick) = (t.to_owned(), want.tick);
        Err(match first_difference(&got, &sim) {
            Some(field) => Difference::Field { topic, tick, field },
            None => Difference::Bytes { topic, tick },
        })
    }

    /// A fault event: not re-simulated (the supervisor's, not the automaton's), but in its
    /// place in the sequence, at its tick's time, a tick the recording holds, noted.
    fn fault(
        &mut self,
        m: &Stored,
        e: &proto::Event,
        model: &Model,
    ) -> std::result::Result<(), Difference> {
        let seq = self.compared.get(TOPIC_EVENTS).copied().unwrap_or(0) + self.faults;
        let want = crate::nanos(model.time(e.tick));
        let problem = if u64::from(m.header.sequence) != seq {
            Some(FaultProblem::Sequence {
                found: m.header.sequence,
                expected: seq,
            })
        } else if m.header.log_time != want || m.header.publish_time != want {
            Some(FaultProblem::Times {
                log_time: m.header.log_time,
                publish_time: m.header.publish_time,
                expected: want,
            })
        } else if self.log.last_state().is_none_or(|last| e.tick > last) {
            Some(FaultProblem::NoState)
        } else if e.outcome != "noted" {
            Some(FaultProblem::Outcome {
                found: e.outcome.clone(),
            })
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(Difference::Fault {
                tick: e.tick,
                event: e.event.clone(),
                problem,
            });
        }
        self.faults += 1;
        Ok(())
    }

    /// A latency message: not deterministic, but one per tick at most, in order.
    fn latency(&mut self, m: &Stored) -> std::result::Result<(), Difference> {
        let l: proto::Latency = decode(m)?;
        if m.header.log_time != m.header.publish_time {
            return Err(Difference::LatencyTimes {
                tick: l.tick,
                log_time: m.header.log_time,
                publish_time: m.header.publish_time,
            });
        }
        if let Some(after) = self.latency_tick.filter(|&last| l.tick <= last) {
            return Err(Difference::LatencyOrder {
                tick: l.tick,
                after,
            });
        }
        self.latency_tick = Some(l.tick);
        Ok(())
    }
}

/// Recorded message `m` on topic `t` against `want`, the one the re-simulation writes next
/// there: its tick, its sequence number (`sequence`: its place on the channel) and its times.
fn in_its_place(
    t: &str,
    m: &Stored,
    want: &Want,
    sequence: u64,
) -> std::result::Result<(), Difference> {
    let topic = t.to_owned();
    let tick = recorded_tick(m).unwrap_or(want.tick);
    if tick != want.tick && with_tick(m, want.tick).is_some_and(|b| b == want.body) {
        let field = FieldDifference {
            path: "tick".into(),
            left: tick.to_string(),
            right: want.tick.to_string(),
        };
        let tick = want.tick;
        return Err(Difference::Field { topic, tick, field });
    }
    if tick > want.tick {
        let (tick, next) = (want.tick, tick);
        return Err(Difference::Missing { topic, tick, next });
    }
    if tick < want.tick {
        let due = want.tick;
        return Err(Difference::Repeated { topic, tick, due });
    }
    let h = &m.header;
    if u64::from(h.sequence) != sequence {
        return Err(Difference::Sequence {
            topic,
            tick,
            sequence: h.sequence,
            expected: sequence,
        });
    }
    if h.log_time != want.t_ns || h.publish_time != want.t_ns {
        return Err(Difference::Times {
            topic,
            tick,
            log_time: h.log_time,
            publish_time: h.publish_time,
            expected: want.t_ns,
        });
    }
    Ok(())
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
