//! The terminal view of `hmas top`: the run's line and a table of its processes, redrawn every
//! interval; keys sort the table and quit.

use crate::snapshot::{Row, Sampler, Snapshot};
use anyhow::Result;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Paragraph, Row as TableRow, Table};
use ratatui::Frame;
use std::time::{Duration, Instant};

/// How the table is ordered (`s` cycles).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Order {
    /// By name (the run's own order: plant, coordinator, agents, recorder).
    #[default]
    Name,
    /// The busiest first.
    Cpu,
    /// The slowest p99 (loop or reply) first.
    Latency,
}

impl Order {
    fn next(self) -> Self {
        match self {
            Self::Name => Self::Cpu,
            Self::Cpu => Self::Latency,
            Self::Latency => Self::Name,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Name => "name",
            Self::Cpu => "CPU",
            Self::Latency => "p99",
        }
    }

    /// Sorts `rows` so.
    pub fn sort(self, rows: &mut [Row]) {
        let p99 = |r: &Row| r.loop_us.or(r.reply_us).map_or(0.0, |s| s.p99);
        match self {
            Self::Name => {}
            Self::Cpu => {
                let cpu = |r: &Row| r.cpu_percent.unwrap_or(-1.0);
                rows.sort_by(|a, b| cpu(b).total_cmp(&cpu(a)));
            }
            Self::Latency => rows.sort_by(|a, b| p99(b).total_cmp(&p99(a))),
        }
    }
}

/// Shows run `sampler` in the terminal until `q`, Esc or Ctrl-C, or the run ends; redraws
/// every `interval`. Returns whether the run ended while shown.
pub fn show(sampler: &mut Sampler, interval: Duration) -> Result<bool> {
    let mut terminal = ratatui::try_init()?;
    let out = shown(&mut terminal, sampler, interval);
    ratatui::restore();
    out
}

fn shown(
    terminal: &mut ratatui::DefaultTerminal,
    sampler: &mut Sampler,
    interval: Duration,
) -> Result<bool> {
    let mut order = Order::default();
    let mut snapshot = sampler.sample();
    let mut next = Instant::now() + interval;
    loop {
        terminal.draw(|f| draw(f, &snapshot, order))?;
        let wait = next.saturating_duration_since(Instant::now());
        if event::poll(wait)? {
            if let Event::Key(k) = event::read()? {
                if k.kind != KeyEventKind::Press {
                    continue;
                }
                match k.code {
                    KeyCode::Char('q') | KeyCode::Esc => return Ok(false),
                    KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => {
                        return Ok(false)
                    }
                    KeyCode::Char('s') => order = order.next(),
                    _ => {}
                }
            }
            continue;
        }
        if !sampler.live() {
            return Ok(true);
        }
        snapshot = sampler.sample();
        next = Instant::now() + interval;
    }
}

/// A spread's p50/p99, µs.
fn spread(s: Option<hmas_plumbing::live::Spread>) -> String {
    s.map_or_else(|| "—".into(), |s| format!("{:.1} / {:.1}", s.p50, s.p99))
}

fn draw(f: &mut Frame, s: &Snapshot, order: Order) {
    let [head, table, keys] = Layout::vertical([
        Constraint::Length(3),
        Constraint::Min(3),
        Constraint::Length(1),
    ])
    .areas(f.area());
    let what = [s.scenario.as_deref(), s.mode.as_deref(), s.link.as_deref()];
    let what: Vec<&str> = what.into_iter().flatten().collect();
    let lines = vec![
        Line::from(format!("hmas top — run {} — {}", s.run, what.join(" · "))),
        Line::from(format!(
            "tick {} / {}   t = {:.3} s   {:.0} ticks/s   formation {}   coupling {}",
            s.tick, s.ticks, s.t, s.ticks_per_s, s.formation, s.coupling
        )),
        Line::from(format!(
            "events {}   late ticks {}   missed controls {}   rejected {}",
            s.events, s.late, s.missed, s.rejected
        )),
    ];
    f.render_widget(Paragraph::new(lines), head);
    let mut rows = s.processes.clone();
    order.sort(&mut rows);
    let header = [
        "process",
        "pid",
        "CPU %",
        "RSS MiB",
        "phase",
        "beat ms",
        "loop/reply µs p50 / p99",
        "late/missed",
        "behind",
        "state",
    ];
    let body = rows.iter().map(|r| {
        TableRow::new([
            if r.external {
                format!("{} (yours)", r.name)
            } else {
                r.name.clone()
            },
            r.pid.to_string(),
            r.cpu_percent.map_or("—".into(), |c| format!("{c:.0}")),
            r.rss_mib.map_or("—".into(), |m| format!("{m:.1}")),
            r.phase.clone(),
            format!("{:.0}", r.beat_age_ms),
            spread(r.loop_us.or(r.reply_us)),
            r.late_or_missed.map_or("—".into(), |n| n.to_string()),
            r.behind.to_string(),
            r.state.clone(),
        ])
    });
    let widths = [
        Constraint::Length(18),
        Constraint::Length(8),
        Constraint::Length(6),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(24),
        Constraint::Length(12),
        Constraint::Length(7),
        Constraint::Min(6),
    ];
    let table_widget = Table::new(body, widths)
        .header(TableRow::new(header).style(Style::new().add_modifier(Modifier::BOLD)))
        .block(Block::bordered().title(format!(" processes, by {} ", order.name())));
    f.render_widget(table_widget, table);
    f.render_widget(Paragraph::new("q quit · s sort (name, CPU, p99)"), keys);
}
