//! `hmas replay`: what a recording holds (`info`, from the summary alone), its figures
//! (`plot`), a bit-for-bit re-simulation (`verify`) and CSV for spreadsheets (`export`).

use anyhow::{anyhow, bail, Context, Result};
use clap::Subcommand;
use hmas_model::{Model, Simulation};
use hmas_recorder::read::{self, EventMsg, MetricsMsg, StateMsg};
use hmas_recorder::schemas::{TOPIC_EVENTS, TOPIC_METRICS, TOPIC_STATE};
use hmas_recorder::Recording;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The replay subcommands.
#[derive(Subcommand)]
pub enum Replay {
    /// Scenario name, duration, ticks, channels and message counts, events taken and final
    /// metrics — read from the file's summary, without scanning it.
    Info {
        /// The recording.
        file: PathBuf,
    },
    /// Draws the paper's figures as SVG and PNG: trajectories with obstacles and formation
    /// snapshots, e(t) and Φ(t); for a sweep's `sweep.json`, γ_T against ρ and δ.
    Plot {
        /// The recording (or a sweep's `sweep.json`).
        file: PathBuf,
        /// Directory for the figures (default: `<file stem>-plots` beside the file).
        #[arg(short, long, value_name = "DIR")]
        output: Option<PathBuf>,
    },
    /// Re-simulates from the attached scenario and checks every recorded state bit for bit.
    Verify {
        /// The recording.
        file: PathBuf,
    },
    /// Writes states and metrics as CSV (`states.csv`, `metrics.csv`).
    Export {
        /// The recording.
        file: PathBuf,
        /// CSV (the only format so far).
        #[arg(long, required = true)]
        csv: bool,
        /// Directory for the CSV files (default: the current directory).
        #[arg(short, long, value_name = "DIR", default_value = ".")]
        output: PathBuf,
    },
}

/// Runs one replay subcommand.
pub fn run(what: Replay) -> Result<ExitCode> {
    match what {
        Replay::Info { file } => info(&file),
        Replay::Plot { file, output } => plot(&file, output),
        Replay::Verify { file } => verify(&file),
        Replay::Export { file, output, .. } => export(&file, &output),
    }
}

fn info(file: &Path) -> Result<ExitCode> {
    let info = read::info(file)?;
    let get = |m: &std::collections::BTreeMap<String, String>, k: &str| {
        m.get(k).cloned().unwrap_or_else(|| "-".into())
    };
    println!("{}", file.display());
    println!(
        "scenario:  {} (sha256 {})",
        get(&info.hmas, "name"),
        get(&info.hmas, "scenario_sha256")
    );
    println!("written by hmas {}", get(&info.hmas, "version"));
    let (start, end) = info.time_range;
    println!(
        "duration:  {:.3} s of simulated time ({} ns to {} ns)",
        (end - start) as f64 * 1e-9,
        start,
        end
    );
    if info.run.is_empty() {
        println!("run:       no closing record: the run did not finish");
    } else {
        println!(
            "ticks:     {} (last recorded tick; t_end = {} s)",
            get(&info.run, "last_tick"),
            get(&info.run, "t_end")
        );
        if info.run.contains_key("recovered") {
            println!("           (rebuilt by `hmas recover`)");
        }
        let taken = get(&info.run, "events_taken");
        println!(
            "events taken: {}",
            if taken.is_empty() {
                "none".into()
            } else {
                taken
            }
        );
        println!("final metrics: {}", get(&info.run, "final_metrics"));
    }
    println!("channels:");
    for (topic, count) in &info.channels {
        println!("  {topic:<18} {count:>10} messages");
    }
    Ok(ExitCode::SUCCESS)
}

/// The model a recording was made from, loaded from its attachment.
fn attached_model(rec: &Recording) -> Result<Model> {
    let text = rec.scenario()?;
    Model::load(
        &text,
        &format!(
            "{} (attached {})",
            rec.path(),
            hmas_recorder::schemas::ATTACHMENT
        ),
    )
    .map_err(|e| anyhow!(e))
}

fn plot(file: &Path, output: Option<PathBuf>) -> Result<ExitCode> {
    let stem = file
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    let dir = output.unwrap_or_else(|| file.with_file_name(format!("{stem}-plots")));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let written = if file.extension().is_some_and(|e| e == "json") {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("cannot read {}", file.display()))?;
        let points = sweep_points(file, &text)?;
        crate::plot::plot_sweep(&stem, &points, &dir)?
    } else {
        let rec = Recording::open(file)?;
        let model = attached_model(&rec)?;
        let states: Vec<StateMsg> = rec.messages(TOPIC_STATE)?;
        let metrics: Vec<MetricsMsg> = rec.messages(TOPIC_METRICS)?;
        let events: Vec<EventMsg> = rec.messages(TOPIC_EVENTS)?;
        crate::plot::plot_run(&model, &states, &metrics, &events, &dir)?
    };
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The (ρ, δ, γ_T) points of a sweep table written by `hmas sim SWEEP --out DIR`.
fn sweep_points(file: &Path, text: &str) -> Result<Vec<(f64, f64, f64)>> {
    let v: serde_json::Value =
        serde_json::from_str(text).with_context(|| format!("{}: not JSON", file.display()))?;
    let rows = v
        .as_array()
        .ok_or_else(|| anyhow!("{}: expected the array of a sweep table", file.display()))?;
    rows.iter()
        .enumerate()
        .map(|(k, p)| {
            let num = |key: &str| {
                p[key].as_f64().ok_or_else(|| {
                    anyhow!("{}: entry {} has no number `{key}`", file.display(), k + 1)
                })
            };
            Ok((num("rho")?, num("delta")?, num("gamma")?))
        })
        .collect()
}

fn verify(file: &Path) -> Result<ExitCode> {
    let rec = Recording::open(file)?;
    let model = attached_model(&rec)?;
    let states: Vec<StateMsg> = rec.messages(TOPIC_STATE)?;
    if states.is_empty() {
        bail!("{}: holds no state messages to verify", file.display());
    }
    let mut next = states.iter().peekable();
    let mut first_difference: Option<String> = None;
    let mut checked = 0u64;
    let mut sim = Simulation::new(&model);
    while next.peek().is_some() && first_difference.is_none() {
        let last = sim.done();
        sim.advance(&mut |tick| {
            let Some(s) = next.next_if(|s| s.tick == tick.k) else {
                return;
            };
            checked += 1;
            first_difference = compare(s, tick.x, model.dim);
        });
        if last {
            break;
        }
    }
    if let Some(diff) = first_difference {
        eprintln!("hmas: {}: verify FAILED: {diff}", file.display());
        return Ok(ExitCode::FAILURE);
    }
    if let Some(s) = next.next() {
        eprintln!(
            "hmas: {}: verify FAILED: state of tick {} was never reached by the re-simulation",
            file.display(),
            s.tick
        );
        return Ok(ExitCode::FAILURE);
    }
    println!("{}: verified {checked} recorded states bit for bit against a re-simulation of the attached scenario", file.display());
    Ok(ExitCode::SUCCESS)
}

/// The first difference between a recorded state and the simulated one, if any.
fn compare(s: &StateMsg, x: &[hmas_model::Vec3], dim: usize) -> Option<String> {
    if s.agents.len() != x.len() {
        return Some(format!(
            "tick {}: {} agents recorded, {} simulated",
            s.tick,
            s.agents.len(),
            x.len()
        ));
    }
    for (a, sim) in s.agents.iter().zip(x) {
        for axis in 0..dim {
            let (got, want) = (a.x.get(axis).copied().unwrap_or(f64::NAN), sim[axis]);
            if got.to_bits() != want.to_bits() {
                return Some(format!(
                    "first difference at tick {}, agent {}, axis {axis}: recorded {got:?}, re-simulated {want:?}",
                    s.tick, a.id
                ));
            }
        }
    }
    None
}

fn export(file: &Path, dir: &Path) -> Result<ExitCode> {
    let rec = Recording::open(file)?;
    let model = attached_model(&rec)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let axes = ["x", "y", "z"];
    let states: Vec<StateMsg> = rec.messages(TOPIC_STATE)?;
    let mut header = vec![
        "tick".to_string(),
        "t".into(),
        "formation".into(),
        "coupling".into(),
        "agent".into(),
    ];
    for v in ["x", "u", "w"] {
        header.extend(axes[..model.dim].iter().map(|a| format!("{v}_{a}")));
    }
    let states_csv = dir.join("states.csv");
    let mut out = csv_file(&states_csv, &header.join(","))?;
    for s in &states {
        for a in &s.agents {
            let nums: Vec<String> =
                a.x.iter()
                    .chain(&a.u)
                    .chain(&a.w)
                    .map(|v| format!("{v:?}"))
                    .collect();
            writeln!(
                out,
                "{},{:?},{},{},{},{}",
                s.tick,
                s.t,
                s.formation,
                s.coupling,
                a.id,
                nums.join(",")
            )?;
        }
    }
    out.flush()?;
    let metrics: Vec<MetricsMsg> = rec.messages(TOPIC_METRICS)?;
    let metrics_csv = dir.join("metrics.csv");
    let mut out = csv_file(
        &metrics_csv,
        "tick,t,phi,e,e_abs,min_clearance,min_separation,penetrations",
    )?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:?}"));
    for m in &metrics {
        writeln!(
            out,
            "{},{:?},{:?},{:?},{:?},{},{},{}",
            m.tick,
            m.t,
            m.phi,
            m.e,
            m.e_abs,
            opt(m.min_clearance),
            opt(m.min_separation),
            m.penetrations
        )?;
    }
    out.flush()?;
    println!(
        "wrote {} ({} rows) and {} ({} rows)",
        states_csv.display(),
        states.iter().map(|s| s.agents.len()).sum::<usize>(),
        metrics_csv.display(),
        metrics.len()
    );
    Ok(ExitCode::SUCCESS)
}

fn csv_file(path: &Path, header: &str) -> Result<std::io::BufWriter<std::fs::File>> {
    let f =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    writeln!(w, "{header}")?;
    Ok(w)
}
