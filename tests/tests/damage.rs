//! Damaged recordings against every reader of the real `hmas` binary: bit flips, zeroed
//! ranges and truncations of a real recording. Each reader either succeeds (damage it does
//! not read, such as the data for `replay info`) or exits 1 with one line naming the file —
//! never a signal, a panic or an abort. Bounded here (`HMAS_DAMAGE_CASES`, default 40); the
//! longer run is in RELIABILITY.md. Inputs that once failed are kept in
//! `tests/data/damage-regressions.txt` and always run.

use hmas_tests::{hmas, root, scenario, Rng};
use std::path::{Path, PathBuf};

/// One way to damage a file.
#[derive(Clone, Copy, Debug)]
enum Damage {
    /// Flip bit `bit` of byte `at`.
    Flip { at: usize, bit: u8 },
    /// Zero `len` bytes from `at`.
    Zero { at: usize, len: usize },
    /// Keep the first `len` bytes.
    Truncate { len: usize },
}

impl Damage {
    fn apply(self, good: &[u8]) -> Vec<u8> {
        let mut b = good.to_vec();
        match self {
            Damage::Flip { at, bit } => b[at % good.len()] ^= 1 << (bit % 8),
            Damage::Zero { at, len } => {
                let at = at % good.len();
                let end = (at + len).min(good.len());
                b[at..end].fill(0);
            }
            Damage::Truncate { len } => b.truncate(len % good.len()),
        }
        b
    }

    /// A line of the regressions file: `flip AT BIT`, `zero AT LEN`, `truncate LEN`.
    fn parse(line: &str) -> Option<Self> {
        let w: Vec<&str> = line.split_whitespace().collect();
        let n = |i: usize| w.get(i)?.parse::<usize>().ok();
        match *w.first()? {
            "flip" => Some(Damage::Flip {
                at: n(1)?,
                bit: n(2)? as u8,
            }),
            "zero" => Some(Damage::Zero {
                at: n(1)?,
                len: n(2)?,
            }),
            "truncate" => Some(Damage::Truncate { len: n(1)? }),
            _ => None,
        }
    }
}

/// A damage somewhere in a file of `len` bytes; a third of them in its last 4 KiB (summary,
/// footer), where random places rarely fall.
fn damage(r: &mut Rng, len: usize) -> Damage {
    let tail = len.saturating_sub(4096);
    let at = match r.bits() % 3 {
        0 => tail + (r.bits() as usize) % (len - tail),
        _ => (r.bits() as usize) % len,
    };
    match r.bits() % 3 {
        0 => Damage::Flip {
            at,
            bit: (r.bits() % 8) as u8,
        },
        1 => Damage::Zero {
            at,
            len: 1 + (r.bits() as usize) % 4096,
        },
        _ => Damage::Truncate { len: at },
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-damage-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs every reader on `file`; returns the failures (a signal, a panic, not one line).
fn readers(file: &Path, out: &Path) -> Vec<String> {
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let fixed = out.join("fixed.mcap");
    let commands: [Vec<&str>; 6] = [
        vec!["replay", "info", f],
        vec!["replay", "verify", f],
        vec!["replay", "cat", f],
        vec!["replay", "export", "--csv", f, "-o", o],
        vec!["replay", "plot", f, "-o", o],
        vec!["recover", f, "-o", fixed.to_str().unwrap()],
    ];
    let mut failures = Vec::new();
    for args in commands {
        let r = hmas(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        let lines: Vec<&str> = err.lines().collect();
        let fine = match r.status.code() {
            Some(0) => !err.contains("panicked"),
            Some(1) => lines.len() == 1 && lines[0].starts_with("hmas: ") && lines[0].contains(f),
            _ => false,
        };
        if !fine {
            failures.push(format!("{args:?}: {:?}: {err}", r.status));
        }
    }
    failures
}

/// The recording every case damages: paper-fig3 over 3 s (four chunks).
fn good(dir: &Path) -> Vec<u8> {
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let short = dir.join("short.toml");
    std::fs::write(&short, text.replace("duration = 30.0", "duration = 3.0")).unwrap();
    let file = dir.join("good.mcap");
    let o = hmas(&[
        "sim",
        short.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read(file).unwrap()
}

fn run_cases(name: &str, cases: impl IntoIterator<Item = Damage>) {
    let dir = temp_dir(name);
    let good = good(&dir);
    let (file, out) = (dir.join("damaged.mcap"), dir.join("out"));
    std::fs::write(&file, &good).unwrap();
    assert_eq!(
        readers(&file, &out),
        Vec::<String>::new(),
        "the undamaged file"
    );
    let mut failures = Vec::new();
    for d in cases {
        std::fs::write(&file, d.apply(&good)).unwrap();
        failures.extend(
            readers(&file, &out)
                .into_iter()
                .map(|f| format!("{d:?}: {f}")),
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn damaged_recordings_give_one_error_line_never_a_signal() {
    let n: usize = std::env::var("HMAS_DAMAGE_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let len = good(&temp_dir("len")).len();
    run_cases("random", (0..n).map(|_| damage(&mut rng, len)));
}

#[test]
fn damage_that_once_failed_still_gives_one_error_line() {
    let text = std::fs::read_to_string(root().join("tests/data/damage-regressions.txt")).unwrap();
    let cases: Vec<Damage> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| Damage::parse(l).unwrap_or_else(|| panic!("bad line: {l}")))
        .collect();
    assert!(!cases.is_empty());
    run_cases("regressions", cases);
}
