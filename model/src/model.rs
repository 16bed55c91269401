//! A validated model: what a scenario file means once every check of docs/model.md has passed.
//! [`Model::load`] is the only way in; every error names the file, the field, the value and
//! what would be valid.

use crate::automaton::{Automaton, Edge, Guard, Trigger, TriggerKind};
use crate::coupling::{Coupling, CouplingMatrix, Switching};
use crate::error::{Result, ScenarioError};
use crate::expr::TimeExpr;
use crate::formation::{Formation, Group};
use crate::law::Law;
use crate::obstacle::Obstacle;
use crate::path::Path;
use crate::scenario::*;
use crate::Vec3;
use std::collections::{BTreeMap, HashSet};

mod obstacles;
pub use obstacles::default_name;

/// Tolerance of the checks on J and Δ (docs/model.md, "The coupling J(t)", "Formations").
const TOL: f64 = 1e-9;

/// Obstacle avoidance parameters, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Avoidance {
    /// Whether `w_i` acts.
    pub enabled: bool,
    /// ρ (33).
    pub rho: f64,
    /// δ (33).
    pub delta: f64,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Model {
    /// The scenario's name.
    pub name: String,
    /// What it shows.
    pub description: String,
    /// Dimension n (2 or 3).
    pub dim: usize,
    /// Tick length.
    pub dt: f64,
    /// Number of ticks K = round(duration / dt).
    pub ticks: u64,
    /// Where `f` is evaluated.
    pub f_argument: FArgument,
    /// Initial positions `x_i(0)`.
    pub x0: Vec<Vec3>,
    /// Disturbance gains `c_i` (`C_i = c_i I`).
    pub c: Vec<f64>,
    /// The formation law (4).
    pub law: Law,
    /// Paths, indexed by groups; `path_names[k]` names `paths[k]`.
    pub paths: Vec<Path>,
    /// Names of the paths.
    pub path_names: Vec<String>,
    /// Coupling matrices and switching.
    pub coupling: Coupling,
    /// Obstacle avoidance parameters.
    pub avoidance: Avoidance,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Formations, the automaton's vertices.
    pub formations: Vec<Formation>,
    /// The automaton.
    pub automaton: Automaton,
    /// Where `hmas run` runs the agents unless told otherwise (`[launch]`; not part of the
    /// model's dynamics).
    pub launch: LaunchSpec,
}

/// The SHA-256 of a scenario text: what the processes of one run compare to be sure they run
/// the same scenario, and what a recording names its scenario by.
pub fn scenario_hash(text: &str) -> [u8; 32] {
    use sha2::{Digest, Sha256};
    Sha256::digest(text.as_bytes()).into()
}

impl Model {
    /// Parses and validates scenario text; `file` names it in errors.
    pub fn load(text: &str, file: &str) -> Result<Model> {
        let raw = parse::<ScenarioFile>(text).map_err(|e| e.in_file(file))?;
        Model::from_spec(&raw).map_err(|e| e.in_file(file))
    }

    /// Validates an already-parsed scenario.
    pub fn from_spec(s: &ScenarioFile) -> Result<Model> {
        let dim = check_dim(s.dim)?;
        let dt = positive("dt", s.dt)?;
        let duration = positive("duration", s.duration)?;
        let n = s.agents.len();
        if n == 0 {
            return Err(ScenarioError::at(
                "agents",
                "[]",
                "at least one agent is needed",
            ));
        }
        let x0 = s
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| vector(&format!("agents[{}].position", i + 1), &a.position, dim))
            .collect::<Result<Vec<_>>>()?;
        let c = s
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| non_negative(&format!("agents[{}].c", i + 1), a.c))
            .collect::<Result<Vec<_>>>()?;
        let law = law(&s.law)?;
        let (paths, path_names) = paths(&s.paths, dim)?;
        let coupling = coupling(&s.coupling, n, dt)?;
        let avoidance = Avoidance {
            enabled: s.avoidance.enabled,
            rho: non_negative("avoidance.rho", s.avoidance.rho)?,
            delta: positive("avoidance.delta", s.avoidance.delta)?,
        };
        let obstacles = obstacles::obstacles(&s.obstacles, dim)?;
        let formations = formations(&s.formations, n, dim, &path_names)?;
        let ticks = to_ticks("duration", duration, dt)?;
        let automaton = automaton(
            &s.automaton,
            &formations,
            &coupling,
            &obstacles,
            dim,
            dt,
            ticks,
        )?;
        let model = Model {
            name: s.name.clone(),
            description: s.description.clone(),
            dim,
            dt,
            ticks,
            f_argument: s.f_argument,
            x0,
            c,
            law,
            paths,
            path_names,
            coupling,
            avoidance,
            obstacles,
            formations,
            automaton,
            launch: launch(&s.launch, n)?,
        };
        let bound = crate::stability::dt_bound(
            model.agents(),
            model.law.phi0(),
            &model.formations,
            &model.coupling.matrices,
        );
        if dt >= bound {
            return Err(ScenarioError::at(
                "dt",
                dt,
                format!(
                    "the sampled loop is unstable: the largest stable dt is {bound:.6e} \
                     (2 / λ_max of the φ(0)-weighted formation Laplacian plus J); use a smaller dt"
                ),
            ));
        }
        Ok(model)
    }

    /// Number of agents N.
    pub fn agents(&self) -> usize {
        self.x0.len()
    }

    /// `t_k = k · dt`, always a product, never accumulated.
    #[inline]
    pub fn time(&self, k: u64) -> f64 {
        k as f64 * self.dt
    }

    /// Index of the formation named `name`.
    pub fn formation_index(&self, name: &str) -> Option<usize> {
        self.formations.iter().position(|f| f.name == name)
    }

    /// The same model with other avoidance parameters ρ and δ (a sweep point).
    pub fn with_avoidance(&self, rho: f64, delta: f64) -> Result<Model> {
        let mut m = self.clone();
        m.avoidance.rho = non_negative("sweep.rho", rho)?;
        m.avoidance.delta = positive("sweep.delta", delta)?;
        Ok(m)
    }

    /// Warnings that do not stop a run: formation switches asking the law to act on errors far
    /// beyond its reach `L_a` (docs/model.md, "Errata": "Reconfiguration needs reach").
    pub fn warnings(&self) -> Vec<String> {
        let reach = 2.0 * self.law.l_a;
        self.automaton
            .edges
            .iter()
            .filter_map(|e| {
                let (a, b) = (&self.formations[e.from], &self.formations[e.to]);
                let worst = (0..self.agents())
                    .flat_map(|i| (i + 1..self.agents()).map(move |j| (i, j)))
                    .filter(|&(i, j)| b.linked(i, j))
                    .map(|(i, j)| (b.delta(i, j) - a.delta(i, j)).norm())
                    .fold(0.0, f64::max);
                (worst > reach).then(|| {
                    format!(
                        "edge `{}` --{}--> `{}` asks for formation errors up to {worst:.3}, \
                         beyond 2·L_a = {reach:.3}: φ barely acts there and the switch may not converge",
                        a.name, e.event, b.name
                    )
                })
            })
            .collect()
    }
}

/// Deserializes TOML into `T`, turning a parse error into one that names the field path.
/// Array elements in field paths count from 1, like agents.
pub fn parse<T: serde::de::DeserializeOwned>(text: &str) -> Result<T> {
    let de = toml::Deserializer::parse(text).map_err(|e| toml_error(text, String::new(), e))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = field_path(e.path());
        toml_error(text, path, e.into_inner())
    })
}

/// A serde path as `a.b[1].c`, elements counted from 1.
fn field_path(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out += &format!("[{}]", index + 1),
            Segment::Map { key } | Segment::Enum { variant: key } => {
                if !out.is_empty() {
                    out.push('.');
                }
                out += key;
            }
            Segment::Unknown => out += ".?",
        }
    }
    out
}

fn toml_error(text: &str, path: String, e: toml::de::Error) -> ScenarioError {
    let at = e.span().map_or(String::new(), |span| {
        let before = &text[..span.start.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        format!(" at line {line}, column {col}")
    });
    let msg = e.message().trim_end().to_string();
    let path = match (path.is_empty(), e.span()) {
        (true, Some(span)) => key_at(text, span.start).unwrap_or_default(),
        _ => path,
    };
    ScenarioError::at(
        path,
        "",
        format!("{msg}{at} (see README, \"Scenario files\")"),
    )
}

/// The key whose line holds byte `at` of `text` (`table.key`, from the table header above
/// it), for a syntax error that the parser places but does not name; none when `at` lies in
/// a comment (what is wrong there is no field's).
fn key_at(text: &str, at: usize) -> Option<String> {
    let at = (0..=at.min(text.len()))
        .rev()
        .find(|&i| text.is_char_boundary(i))?;
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    if in_comment(&text[start..at]) {
        return None;
    }
    let line = text[start..].lines().next()?;
    let key = line.split_once('=')?.0.trim();
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let table = text[..start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// Whether the end of `line` (a line of TOML up to some byte) is inside a comment: past a `#`
/// that no string holds.
fn in_comment(line: &str) -> bool {
    let mut quote = None;
    let mut escaped = false;
    for c in line.chars() {
        match (quote, c) {
            (Some('"'), '\\') if !escaped => {
                escaped = true;
                continue;
            }
            (Some(q), c) if c == q && !escaped => quote = None,
            (None, '"' | '\'') => quote = Some(c),
            (None, '#') => return true,
            _ => {}
        }
        escaped = false;
    }
    false
}

fn check_dim(dim: usize) -> Result<usize> {
    match dim {
        2 | 3 => Ok(dim),
        _ => Err(ScenarioError::at("dim", dim, "must be 2 or 3")),
    }
}

fn positive(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ScenarioError::at(
            field,
            v,
            "must be a finite number greater than 0",
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(ScenarioError::at(field, v, "must be a finite number ≥ 0"))
    }
}

/// Seconds to whole ticks, `round(T / dt)` (docs/model.md, "Conventions").
fn to_ticks(field: &str, seconds: f64, dt: f64) -> Result<u64> {
    let k = (seconds / dt).round();
    if !(k.is_finite() && (0.0..1e12).contains(&k)) {
        return Err(ScenarioError::at(
            field,
            seconds,
            format!("must be between 0 and 1e12·dt (dt = {dt})"),
        ));
    }
    Ok(k as u64)
}

fn vector(field: &str, v: &[f64], dim: usize) -> Result<Vec3> {
    if v.len() != dim {
        return Err(ScenarioError::at(
            field,
            format!("{v:?}"),
            format!("must have {dim} components (dim = {dim})"),
        ));
    }
    if let Some(k) = v.iter().position(|c| !c.is_finite()) {
        return Err(ScenarioError::at(
            format!("{field}[{}]", k + 1),
            v[k],
            "must be finite",
        ));
    }
    let mut out = Vec3::zeros();
    out.as_mut_slice()[..dim].copy_from_slice(v);
    Ok(out)
}

/// The agent index (from 0) of `agent:I` (I from 1, as people number agents), or `None` when
/// `text` is not that.
pub fn external_agent(text: &str) -> Option<usize> {
    let i: usize = text.strip_prefix("agent:")?.parse().ok()?;
    i.checked_sub(1)
}

/// `[launch]`: a whole number of agents per process, and one way of saying it; agents from
/// outside that the scenario has.
fn launch(l: &LaunchSpec, n: usize) -> Result<LaunchSpec> {
    for (k, text) in l.external.iter().flatten().enumerate() {
        if external_agent(text).is_none_or(|i| i >= n) {
            return Err(ScenarioError::at(
                format!("launch.external[{}]", k + 1),
                format!("\"{text}\""),
                format!("agent:I with I from 1 to {n} (the agent a process of yours runs)"),
            ));
        }
    }
    if l.agents_per_process == Some(0) {
        return Err(ScenarioError::at(
            "launch.agents_per_process",
            0,
            "a whole number from 1 (1 is a process per agent)",
        ));
    }
    if let (Some(k), Some(_)) = (l.agents_per_process, &l.hosts) {
        return Err(ScenarioError::at(
            "launch.agents_per_process",
            k,
            "either agents_per_process or hosts, not both (hosts says which agents share a process)",
        ));
    }
    Ok(l.clone())
}

fn law(l: &LawSpec) -> Result<Law> {
    for (f, v) in [
        ("law.s_a", l.s_a),
        ("law.l_a", l.l_a),
        ("law.s_r", l.s_r),
        ("law.l_r", l.l_r),
    ] {
        positive(f, v)?;
    }
    if l.l_a <= l.l_r {
        return Err(ScenarioError::at(
            "law.l_a",
            l.l_a,
            format!("constraint (5) needs L_a > L_r, and law.l_r = {}", l.l_r),
        ));
    }
    let law = Law::new(l.s_a, l.l_a, l.s_r, l.l_r);
    if let Some(s) = law.constraint_violation() {
        return Err(ScenarioError::at(
            "law",
            format!(
                "S_a = {}, L_a = {}, S_r = {}, L_r = {}",
                l.s_a, l.l_a, l.s_r, l.l_r
            ),
            format!(
                "violates constraint (5): φ(s) = {:.6} ≤ 0 at s = {s:.6}; raise S_a or lower S_r",
                law.phi(s)
            ),
        ));
    }
    Ok(law)
}

fn paths(specs: &BTreeMap<String, PathSpec>, dim: usize) -> Result<(Vec<Path>, Vec<String>)> {
    if !specs.contains_key("main") {
        let names: Vec<_> = specs.keys().collect();
        return Err(ScenarioError::at(
            "paths",
            format!("{names:?}"),
            "needs a path named `main` ([paths.main])",
        ));
    }
    let mut out = Vec::new();
    for (name, p) in specs {
        out.push(path(&format!("paths.{name}"), p, dim)?);
    }
    Ok((out, specs.keys().cloned().collect()))
}

fn path(field: &str, p: &PathSpec, dim: usize) -> Result<Path> {
    match (&p.waypoints, p.a.is_some() || p.b.is_some()) {
        (Some(_), true) => Err(ScenarioError::at(
            field,
            "both",
            "give either `a`/`b` (a linear path) or `waypoints` and `speed` (a virtual leader), not both",
        )),
        (Some(w), false) => {
            let points = w
                .iter()
                .enumerate()
                .map(|(k, v)| vector(&format!("{field}.waypoints[{}]", k + 1), v, dim))
                .collect::<Result<Vec<_>>>()?;
            if points.len() < 2 {
                return Err(ScenarioError::at(format!("{field}.waypoints"), points.len(), "needs at least 2 waypoints"));
            }
            let speed = p.speed.ok_or_else(|| ScenarioError::at(format!("{field}.speed"), "missing", "a leader path needs a speed > 0"))?;
            Ok(Path::Leader { points, speed: positive(&format!("{field}.speed"), speed)? })
        }
        (None, _) => {
            let mut a = [[0.0; 3]; 3];
            if let Some(rows) = &p.a {
                if rows.len() != dim {
                    return Err(ScenarioError::at(format!("{field}.a"), format!("{rows:?}"), format!("must be {dim} × {dim}")));
                }
                for (r, row) in rows.iter().enumerate() {
                    a[r] = vector(&format!("{field}.a[{}]", r + 1), row, dim)?.into();
                }
            }
            let b = p.b.clone().unwrap_or_default();
            if !b.is_empty() && b.len() != dim {
                return Err(ScenarioError::at(format!("{field}.b"), format!("{b:?}"), format!("must have {dim} components")));
            }
            let b = b
                .iter()
                .enumerate()
                .map(|(k, e)| {
                    TimeExpr::parse(e).map_err(|why| ScenarioError::at(format!("{field}.b[{}]", k + 1), format!("{e:?}"), why))
                })
                .collect::<Result<Vec<_>>>()?;
            Ok(Path::Linear { a, b })
        }
    }
}

fn coupling(c: &CouplingSpec, n: usize, dt: f64) -> Result<Coupling> {
    let mut matrices = Vec::new();
    for (name, rows) in &c.matrices {
        matrices.push(coupling_matrix(
            &format!("coupling.matrices.{name}"),
            name,
            rows,
            n,
        )?);
    }
    let index = |field: &str, name: &str| {
        matrices.iter().position(|m| m.name == name).ok_or_else(|| {
            let known: Vec<_> = c.matrices.keys().collect();
            ScenarioError::at(
                field,
                format!("{name:?}"),
                format!("is not a coupling matrix; known: {known:?}"),
            )
        })
    };
    let switching = match (&c.switching.period, &c.switching.sequence, &c.switching.initial) {
        (Some(period), Some(sequence), None) => {
            positive("coupling.switching.period", *period)?;
            if sequence.is_empty() {
                return Err(ScenarioError::at("coupling.switching.sequence", "[]", "needs at least one matrix name"));
            }
            let sequence = sequence
                .iter()
                .enumerate()
                .map(|(k, s)| index(&format!("coupling.switching.sequence[{}]", k + 1), s))
                .collect::<Result<Vec<_>>>()?;
            let seconds = *period;
            let period = to_ticks("coupling.switching.period", seconds, dt)?;
            if period == 0 {
                return Err(ScenarioError::at("coupling.switching.period", seconds, format!("is shorter than one tick (dt = {dt})")));
            }
            Switching::Periodic { period, sequence }
        }
        (None, None, Some(initial)) => Switching::ByEvent { initial: index("coupling.switching.initial", initial)? },
        _ => {
            return Err(ScenarioError::at(
                "coupling.switching",
                "",
                "give either `period` and `sequence` (periodic switching) or `initial` (switched by automaton edges)",
            ))
        }
    };
    let range_sq = match c.range {
        Some(r) => Some(positive("coupling.range", r)?.powi(2)),
        None => None,
    };
    Ok(Coupling {
        variant: c.variant,
        matrices,
        switching,
        range_sq,
    })
}

fn coupling_matrix(field: &str, name: &str, rows: &[Vec<f64>], n: usize) -> Result<CouplingMatrix> {
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        let shape = format!("{} × {}", rows.len(), rows.first().map_or(0, |r| r.len()));
        return Err(ScenarioError::at(
            field,
            shape,
            format!("must be {n} × {n}: the scenario has {n} agents (section `agents`)"),
        ));
    }
    for (i, row) in rows.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            let at = format!("{field}[{}][{}]", i + 1, j + 1);
            if !v.is_finite() {
                return Err(ScenarioError::at(at, v, "must be finite"));
            }
            if i != j && v < 0.0 {
                return Err(ScenarioError::at(
                    at,
                    v,
                    "off-diagonal entries of J must be ≥ 0 (3)",
                ));
            }
            if (v - rows[j][i]).abs() > TOL {
                return Err(ScenarioError::at(
                    at,
                    v,
                    format!(
                        "J must be symmetric, but J[{}][{}] = {}",
                        j + 1,
                        i + 1,
                        rows[j][i]
                    ),
                ));
            }
        }
        let sum: f64 = row.iter().sum();
        if sum.abs() > TOL {
            return Err(ScenarioError::at(
                format!("{field}[{}]", i + 1),
                format!("{row:?}"),
                format!(
                    "each row of J must sum to 0 (J_ii = −Σ J_ij, (3)), this one sums to {sum}"
                ),
            ));
        }
    }
    let entries = (0..n * n).map(|k| {
        let (i, j) = (k / n, k % n);
        rows[i.min(j)][i.max(j)]
    });
    Ok(CouplingMatrix {
        name: name.to_string(),
        n,
        entries: entries.collect(),
    })
}

fn points(field: &str, v: &[Vec<f64>], dim: usize) -> Result<Vec<Vec3>> {
    v.iter()
        .enumerate()
        .map(|(k, p)| vector(&format!("{field}[{}]", k + 1), p, dim))
        .collect()
}

/// The longest formation name or event label, in bytes: names travel between the processes of
/// a run in fixed-size frames (`hmas_runtime::msg`, on every link), and a longer one would be
/// cut there.
pub const NAME_MAX: usize = 64;

/// A formation name or event label: 1 to [`NAME_MAX`] bytes of printable text.
fn name(field: &str, s: &str) -> Result<()> {
    if let Some(why) = crate::error::unprintable(s) {
        return Err(ScenarioError::at(field, format!("{s:?}"), why));
    }
    if s.is_empty() || s.len() > NAME_MAX {
        return Err(ScenarioError::at(
            field,
            format!("{s:?}"),
            format!(
                "must be 1 to {NAME_MAX} bytes long (it is {}): names travel in fixed-size frames",
                s.len()
            ),
        ));
    }
    Ok(())
}

fn formations(
    specs: &BTreeMap<String, FormationSpec>,
    n: usize,
    dim: usize,
    paths: &[String],
) -> Result<Vec<Formation>> {
    specs
        .iter()
        .map(|(key, f)| {
            let field = format!("formations.{key}");
            name(&field, key)?;
            formation(&field, key, f, n, dim, paths)
        })
        .collect()
}

fn formation(
    field: &str,
    name: &str,
    f: &FormationSpec,
    n: usize,
    dim: usize,
    paths: &[String],
) -> Result<Formation> {
    let groups = groups(field, f, n, paths)?;
    let mut group_of = vec![0; n];
    for (g, grp) in groups.iter().enumerate() {
        for &i in &grp.members {
            group_of[i] = g;
        }
    }
    let offsets = match (&f.offsets, &f.pairs) {
        (Some(_), Some(_)) => {
            return Err(ScenarioError::at(
                field,
                "offsets and pairs",
                "give either `offsets` or `pairs`, not both",
            ))
        }
        (Some(o), None) => {
            if o.len() != n {
                return Err(ScenarioError::at(format!("{field}.offsets"), o.len(), format!("must list one offset per agent: the scenario has {n} agents (section `agents`)")));
            }
            points(&format!("{field}.offsets"), o, dim)?
        }
        (None, Some(p)) => offsets_from_pairs(&format!("{field}.pairs"), p, &groups, n, dim)?,
        (None, None) if f.dismissed => vec![Vec3::zeros(); n],
        (None, None) => {
            return Err(ScenarioError::at(
                field,
                "{}",
                "needs `offsets`, `pairs` or `dismissed = true`",
            ))
        }
    };
    Ok(Formation {
        name: name.to_string(),
        offsets,
        group_of,
        groups,
    })
}

fn groups(field: &str, f: &FormationSpec, n: usize, paths: &[String]) -> Result<Vec<Group>> {
    let main = paths.iter().position(|p| p == "main").unwrap_or(0);
    if f.dismissed {
        if f.groups.is_some() {
            return Err(ScenarioError::at(
                format!("{field}.groups"),
                "given",
                "a dismissed formation has one group per agent; drop `groups`",
            ));
        }
        return Ok((0..n)
            .map(|i| Group {
                members: vec![i],
                path: main,
            })
            .collect());
    }
    let Some(specs) = &f.groups else {
        return Ok(vec![Group {
            members: (0..n).collect(),
            path: main,
        }]);
    };
    let mut seen = vec![false; n];
    let mut out = Vec::new();
    for (g, spec) in specs.iter().enumerate() {
        let gf = format!("{field}.groups[{}]", g + 1);
        let path = paths.iter().position(|p| *p == spec.path).ok_or_else(|| {
            ScenarioError::at(
                format!("{gf}.path"),
                format!("{:?}", spec.path),
                format!("is not a path; known: {paths:?}"),
            )
        })?;
        let mut members = Vec::new();
        for &a in &spec.agents {
            if a == 0 || a > n {
                return Err(ScenarioError::at(
                    format!("{gf}.agents"),
                    a,
                    format!("agents are numbered 1 to {n} (section `agents` has {n})"),
                ));
            }
            if std::mem::replace(&mut seen[a - 1], true) {
                return Err(ScenarioError::at(
                    format!("{gf}.agents"),
                    a,
                    "each agent belongs to exactly one group",
                ));
            }
            members.push(a - 1);
        }
        members.sort_unstable();
        out.push(Group { members, path });
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(ScenarioError::at(
            format!("{field}.groups"),
            missing + 1,
            "this agent is in no group; every agent must be in one",
        ));
    }
    Ok(out)
}

fn number(field: &str, v: &Number) -> Result<f64> {
    let x = match v {
        Number::Value(x) => *x,
        Number::Expr(e) => TimeExpr::parse(e)
            .ok()
            .filter(TimeExpr::is_constant)
            .map(|ex| ex.eval(0.0))
            .ok_or_else(|| {
                ScenarioError::at(
                    field,
                    format!("{e:?}"),
                    "must be a number or a constant expression such as \"sqrt(2)/2\"",
                )
            })?,
    };
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ScenarioError::at(field, x, "must be finite"))
    }
}

/// Explicit pairs as in (37) → offsets, after checking `Δ_ij = −Δ_ji` and every triangle
/// `Δ_ij + Δ_jk = Δ_ik` within each group (docs/model.md, "Formations").
fn offsets_from_pairs(
    field: &str,
    pairs: &[PairSpec],
    groups: &[Group],
    n: usize,
    dim: usize,
) -> Result<Vec<Vec3>> {
    let mut d: Vec<Option<Vec3>> = vec![None; n * n];
    for (k, p) in pairs.iter().enumerate() {
        let pf = format!("{field}[{}]", k + 1);
        for (which, a) in [("i", p.i), ("j", p.j)] {
            if a == 0 || a > n {
                return Err(ScenarioError::at(
                    format!("{pf}.{which}"),
                    a,
                    format!("agents are numbered 1 to {n} (section `agents` has {n})"),
                ));
            }
        }
        if p.i == p.j {
            return Err(ScenarioError::at(
                format!("{pf}.j"),
                p.j,
                "a pair needs two different agents (Δ_ii = 0)",
            ));
        }
        if p.delta.len() != dim {
            return Err(ScenarioError::at(
                format!("{pf}.delta"),
                p.delta.len(),
                format!("must have {dim} components"),
            ));
        }
        let mut v = Vec3::zeros();
        for (c, x) in p.delta.iter().enumerate() {
            v[c] = number(&format!("{pf}.delta[{}]", c + 1), x)?;
        }
        let (i, j) = (p.i - 1, p.j - 1);
        for (slot, val) in [(i * n + j, v), (j * n + i, -v)] {
            if let Some(old) = d[slot] {
                if (old - val).norm() > TOL {
                    return Err(ScenarioError::at(
                        format!("{pf}.delta"),
                        format!("{:?}", &v.as_slice()[..dim]),
                        format!(
                            "contradicts another pair: Δ must be antisymmetric (Δ_{}{} = −Δ_{}{})",
                            p.i, p.j, p.j, p.i
                        ),
                    ));
                }
            }
            d[slot] = Some(val);
        }
    }
    let mut offsets = vec![Vec3::zeros(); n];
    for g in groups {
        let first = g.members[0];
        for &a in &g.members {
            for &b in &g.members {
                if a != b && d[a * n + b].is_none() {
                    return Err(ScenarioError::at(
                        field,
                        format!("Δ_{}{}", a + 1, b + 1),
                        "is missing: give every pair of agents in a group",
                    ));
                }
            }
        }
        for (x, &a) in g.members.iter().enumerate() {
            for (y, &b) in g.members.iter().enumerate().skip(x + 1) {
                for &c in &g.members[y + 1..] {
                    let (ab, bc, ac) = (
                        d[a * n + b].unwrap_or_default(),
                        d[b * n + c].unwrap_or_default(),
                        d[a * n + c].unwrap_or_default(),
                    );
                    let gap = (ab + bc - ac).norm();
                    if gap > TOL {
                        return Err(ScenarioError::at(
                            field,
                            format!("({}, {}, {})", a + 1, b + 1, c + 1),
                            format!("is inconsistent: Δ_{0}{1} + Δ_{1}{2} ≠ Δ_{0}{2} (off by {gap:.3e}); no positions realise these pairs", a + 1, b + 1, c + 1),
                        ));
                    }
                }
            }
            offsets[a] = if a == first {
                Vec3::zeros()
            } else {
                d[first * n + a].unwrap_or_default()
            };
        }
    }
    Ok(offsets)
}

fn automaton(
    a: &AutomatonSpec,
    formations: &[Formation],
    coupling: &Coupling,
    obstacles: &[Obstacle],
    dim: usize,
    dt: f64,
    ticks: u64,
) -> Result<Automaton> {
    let names: Vec<&str> = formations.iter().map(|f| f.name.as_str()).collect();
    let find = |field: &str, name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            ScenarioError::at(
                field,
                format!("{name:?}"),
                format!("is not a formation; known: {names:?}"),
            )
        })
    };
    let initial = find("automaton.initial", &a.initial)?;
    let dwell = to_ticks(
        "automaton.dwell",
        non_negative("automaton.dwell", a.dwell)?,
        dt,
    )?;
    let mut edges: Vec<Edge> = Vec::new();
    let mut seen = HashSet::new();
    for (k, e) in a.edges.iter().enumerate() {
        let ef = format!("automaton.edges[{}]", k + 1);
        name(&format!("{ef}.event"), &e.event)?;
        let from = find(&format!("{ef}.from"), &e.from)?;
        let to = find(&format!("{ef}.to"), &e.to)?;
        if !seen.insert((from, e.event.clone())) {
            return Err(ScenarioError::at(
                format!("{ef}.event"),
                format!("{:?}", e.event),
                format!("a second edge from `{}` on `{}`: the automaton must be deterministic (one edge per formation and event)", e.from, e.event),
            ));
        }
        let coupling = match (&e.coupling, &coupling.switching) {
            (None, _) => None,
            (Some(c), Switching::ByEvent { .. }) => Some(
                coupling
                    .matrices
                    .iter()
                    .position(|m| m.name == *c)
                    .ok_or_else(|| {
                        ScenarioError::at(
                            format!("{ef}.coupling"),
                            format!("{c:?}"),
                            "is not a coupling matrix",
                        )
                    })?,
            ),
            (Some(c), Switching::Periodic { .. }) => {
                return Err(ScenarioError::at(
                    format!("{ef}.coupling"),
                    format!("{c:?}"),
                    "edges set the coupling only with `coupling.switching = { initial = … }`",
                ))
            }
        };
        edges.push(Edge {
            from,
            event: e.event.clone(),
            to,
            coupling,
        });
    }
    let triggers = a
        .triggers
        .iter()
        .enumerate()
        .map(|(k, t)| {
            trigger(
                &format!("automaton.triggers[{}]", k + 1),
                t,
                obstacles,
                dim,
                dt,
                ticks,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let guards = triggers
        .iter()
        .filter(|t| matches!(t.kind, TriggerKind::Guard(_)))
        .count();
    if guards > 64 {
        return Err(ScenarioError::at(
            "automaton.triggers",
            guards,
            "at most 64 guard triggers are supported",
        ));
    }
    Ok(Automaton {
        initial,
        dwell,
        edges,
        triggers,
    })
}

fn trigger(
    field: &str,
    t: &TriggerSpec,
    obstacles: &[Obstacle],
    dim: usize,
    dt: f64,
    ticks: u64,
) -> Result<Trigger> {
    name(&format!("{field}.event"), &t.event)?;
    let obstacle = |f: &str, name: &str| {
        obstacles
            .iter()
            .position(|o| o.name == name)
            .ok_or_else(|| {
                let known: Vec<_> = obstacles.iter().map(|o| o.name.as_str()).collect();
                let hint = if obstacles::is_default_form(name) {
                    " (an obstacle without `name` is `obstacle<k>`, k its place in the file \
                     counted from 1)"
                } else {
                    ""
                };
                ScenarioError::at(
                    f,
                    format!("{name:?}"),
                    format!("is not an obstacle; known: {known:?}{hint}"),
                )
            })
    };
    let kind = match (&t.at, &t.guard) {
        (Some(at), None) => {
            let k = to_ticks(
                &format!("{field}.at"),
                non_negative(&format!("{field}.at"), *at)?,
                dt,
            )?;
            if k >= ticks {
                return Err(ScenarioError::at(
                    format!("{field}.at"),
                    at,
                    format!("is not before the end of the run ({} s)", ticks as f64 * dt),
                ));
            }
            TriggerKind::At(k)
        }
        (None, Some(g)) => TriggerKind::Guard(match g {
            GuardSpec::NearObstacle {
                obstacle: o,
                distance,
                all,
            } => Guard::NearObstacle {
                obstacle: obstacle(&format!("{field}.guard.obstacle"), o)?,
                distance: positive(&format!("{field}.guard.distance"), *distance)?,
                all: *all,
            },
            GuardSpec::PastLine { point, normal } => Guard::PastLine {
                point: vector(&format!("{field}.guard.point"), point, dim)?,
                normal: vector(&format!("{field}.guard.normal"), normal, dim)?,
            },
            GuardSpec::CorridorNarrower { between, ahead } => {
                let bf = format!("{field}.guard.between");
                let [a, b] = between.as_slice() else {
                    return Err(ScenarioError::at(
                        bf,
                        format!("{between:?}"),
                        "must name exactly two obstacles",
                    ));
                };
                Guard::CorridorNarrower {
                    between: [obstacle(&bf, a)?, obstacle(&bf, b)?],
                    ahead: positive(&format!("{field}.guard.ahead"), *ahead)?,
                }
            }
        }),
        _ => {
            return Err(ScenarioError::at(
                field,
                format!("{:?}", t.event),
                "a trigger needs exactly one of `at` (seconds) or `guard`",
            ))
        }
    };
    Ok(Trigger {
        event: t.event.clone(),
        kind,
    })
}
