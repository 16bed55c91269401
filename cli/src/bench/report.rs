//! What `hmas bench` prints and writes: markdown tables (stdout and `bench.md`) — one row per
//! measured combination, then, where the baselines ran, each link's figures side by side —
//! the rows as JSON (`bench.json`) and the latency plot (`latency.{svg,png}`).

use super::{LinkFigures, Row};
use anyhow::{Context, Result};
use std::path::Path;

fn ratio(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |r| format!("{r:.2}"))
}

/// The rows as a markdown table, and the links' table when some row has baselines.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = combinations(rows);
    for (r, o) in rows.iter().filter_map(|r| Some((r, r.outside.as_ref()?))) {
        let agents: Vec<String> = o.agents.iter().map(|a| format!("agent {a}")).collect();
        s +=
            &format!(
            "\n{} from outside{}: reply p50 {:.1} µs, p99 {:.1}, max {:.1}; wake p50 {:.1} µs; \
             {} missed; hmas's own agents in the same run: reply p50 {:.1} µs, p99 {:.1}; \
             {:.1}× theirs at p50\n",
            agents.join(", "),
            o.language.as_ref().map_or_else(String::new, |l| format!(" ({l})")),
            o.reply_us.p50,
            o.reply_us.p99,
            o.reply_us.max,
            o.wake_us.p50,
            o.missed,
            r.reply_us.p50,
            r.reply_us.p99,
            o.reply_over_own
        );
    }
    if rows.iter().any(|r| r.baselines.is_some() && r.ticks > 0) {
        s += "\n";
        s += &links(rows);
    }
    s
}

/// One row per measured combination.
fn combinations(rows: &[Row]) -> String {
    let mut s = String::from(
        "| N | K | mode | wait | cpus | ticks | ticks/s | loop p50 µs | p90 | p99 | p99.9 | max | \
         wake p50 | reply p50 | misses/100k | stalls/100k ms | late ÷ stalls | hop p50 µs | threads p50 | uds p50 | ÷hop | \
         ≤1.5(N+1)hop | ÷threads | ÷uds |\n",
    );
    s += "| ---: | ---: | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | \
          ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: |\n";
    for r in rows {
        if r.ticks == 0 {
            s += &format!(
                "| {} | {} | {} | {} | {} | 0 (cut short: no tick past the warm-up within the \
                 budget) | {:.0} |{}\n",
                r.agents,
                r.agents_per_process,
                r.mode,
                r.wait,
                r.cpus,
                r.ticks_per_s,
                " — |".repeat(17)
            );
            continue;
        }
        let l = &r.loop_us;
        let b = r.baselines.as_ref();
        let cut = if r.cut_short { " (cut short)" } else { "" };
        s +=
            &format!(
            "| {} | {} | {} | {} | {} | {}{cut} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | \
             {:.1} | {:.1} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.agents,
            r.agents_per_process,
            r.mode,
            r.wait,
            r.cpus,
            r.ticks,
            r.ticks_per_s,
            l.p50,
            l.p90,
            l.p99,
            l.p999,
            l.max,
            r.wake_us.p50,
            r.reply_us.p50,
            r.misses_per_100k,
            r.stalls.as_ref().map_or("—".into(), |f| format!("{:.1}", f.per_100k_ms)),
            ratio(r.stalls.as_ref().and_then(|f| f.late_over_stalls)),
            b.map_or("—".into(), |b| format!("{:.1}", b.hop_us.p50)),
            b.and_then(|b| b.threads.as_ref())
                .map_or("—".into(), |t| format!("{:.1}", t.loop_us.p50)),
            b.and_then(|b| b.uds.as_ref())
                .map_or("—".into(), |u| format!("{:.1}", u.loop_us.p50)),
            ratio(b.map(|b| b.over_hop)),
            b.map_or("—", |b| if b.hop_target_met { "yes" } else { "no" }),
            ratio(b.and_then(|b| b.over_threads)),
            ratio(b.and_then(|b| b.over_uds)),
        );
    }
    s
}

/// Per combination with baselines, the runtime (over iceoryx2) and each baseline with the
/// same figures: the links compared.
fn links(rows: &[Row]) -> String {
    let mut s = String::from(
        "| N | K | wait | cpus | link | ticks | ticks/s | loop p50 µs | p90 | p99 | p99.9 | max | \
         wake p50 | wake p99 | reply p50 | reply p99 |\n",
    );
    s += "| ---: | ---: | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | \
          ---: | ---: | ---: |\n";
    for r in rows.iter().filter(|r| r.ticks > 0) {
        let Some(b) = &r.baselines else { continue };
        let hmas = LinkFigures {
            ticks: r.ticks,
            ticks_per_s: r.ticks_per_s,
            loop_us: r.loop_us,
            wake_us: r.wake_us,
            reply_us: r.reply_us,
        };
        // The baselines run a thread or a process per agent.
        let links = [
            ("hmas (iceoryx2)", Some(&hmas), r.agents_per_process),
            ("threads", b.threads.as_ref(), 1),
            ("uds", b.uds.as_ref(), 1),
        ];
        for (name, f, k) in links {
            let Some(f) = f else { continue };
            let l = &f.loop_us;
            s += &format!(
                "| {} | {k} | {} | {} | {name} | {} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | \
                 {:.0} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                r.agents,
                r.wait,
                r.cpus,
                f.ticks,
                f.ticks_per_s,
                l.p50,
                l.p90,
                l.p99,
                l.p999,
                l.max,
                f.wake_us.p50,
                f.wake_us.p99,
                f.reply_us.p50,
                f.reply_us.p99,
            );
        }
    }
    s
}

/// Writes `bench.json`, `bench.md` and `latency.{svg,png}` into `dir`.
pub fn write(dir: &Path, rows: &[Row]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let json = dir.join("bench.json");
    std::fs::write(&json, serde_json::to_string_pretty(rows)?)
        .with_context(|| format!("cannot write {}", json.display()))?;
    let md = dir.join("bench.md");
    std::fs::write(&md, markdown(rows))
        .with_context(|| format!("cannot write {}", md.display()))?;
    let points: Vec<_> = rows
        .iter()
        .map(|r| {
            (
                r.cpus.clone(),
                r.wait.clone(),
                r.agents,
                r.loop_us.p50,
                r.loop_us.p99,
            )
        })
        .collect();
    hmas_plot::plot_latency(&points, dir)?;
    Ok(())
}
