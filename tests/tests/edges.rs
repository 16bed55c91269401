//! The edges a hostile or unlucky user finds, provoked for real: bursts of concurrent
//! `hmas event`s, labels and scenario files with control characters, and text from users or
//! files printed on a terminal.

use hmas_tests::{cat, hmas, hmas_bin, out_dir, scenario, Running};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Whether `bytes` hold a control character other than a line end (what would move a
/// terminal's cursor or clear its screen).
fn raw_control(bytes: &[u8]) -> bool {
    String::from_utf8_lossy(bytes)
        .chars()
        .any(|c| c.is_control() && c != '\n')
}

/// 200 `hmas event`s at once against one run (which admits eight clients of `trigger` at a
/// time): every one ends with the coordinator's answer, or a plain message that says every
/// slot is taken and what to do — never a transport's internal error, never without an
/// outcome.
#[test]
fn two_hundred_concurrent_events_each_get_an_answer() {
    let file = scenario("paper-fig1.toml");
    let run = Running::start(&[file.to_str().unwrap(), "--mode", "realtime"]);
    // Against a run that is going: its start beside 200 starting processes on two CPUs can
    // take longer than an event's 5 s (seen: "timed out after 5s waiting for the coordinator
    // to come up"), and that is not what this is about.
    let attached = Path::new("/tmp/hmas")
        .join(&run.id)
        .join("attached/coordinator");
    let until = Instant::now() + Duration::from_secs(60);
    while !attached.exists() {
        assert!(Instant::now() < until, "the run never got going");
        std::thread::sleep(Duration::from_millis(10));
    }
    let children: Vec<_> = (0..200)
        .map(|_| {
            Command::new(hmas_bin())
                // 200 processes joining iceoryx2 at once keep two CPUs busy for seconds, and
                // the coordinator answers in turn: the default 5 s for an answer is about a
                // stalled run, not about this (seen: 1 in 3 runs timed out).
                .args(["event", "no-such-event", "--run", &run.id])
                .args(["--timeout-ms", "30000"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let (mut answered, mut full) = (0, 0);
    for child in children {
        let o = child.wait_with_output().unwrap();
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        assert!(
            !err.contains("Exceeds") && !err.contains("iceoryx2 client"),
            "{err}"
        );
        if out.starts_with("no-such-event: refused at tick ") && out.contains("no edge") {
            answered += 1;
        } else if err.contains("slots of the `trigger` service is taken")
            && err.contains("try again")
        {
            full += 1;
        } else {
            panic!(
                "an `hmas event` without an answer (exit {:?}): {out}{err}",
                o.status
            );
        }
    }
    println!("{answered} answered, {full} told every slot is taken");
    assert!(answered > 0);
    assert_eq!(answered + full, 200);
    assert!(hmas(&["stop", &run.id]).status.success());
    let _ = run.finish();
}

/// A label with a control character (ESC, which clears a terminal's screen when echoed) is
/// refused by `hmas event` before it is sent, and its message shows the character escaped.
/// One that reaches the coordinator from another client is refused there, saying why, and is
/// never recorded; a scenario whose label holds one does not load.
#[test]
fn hostile_labels_are_refused_and_never_echoed_raw() {
    let clear = "\u{1b}[2J";
    let o = hmas(&["event", clear]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`\\u{1b}[2J`") && err.contains("U+001B"),
        "{err}"
    );
    assert!(!raw_control(&o.stderr) && !raw_control(&o.stdout), "{err}");
    // From a client that does not check: the coordinator refuses it.
    let dir = out_dir("edges", "labels");
    let out = dir.join("run.mcap");
    let file = scenario("paper-fig1.toml");
    let run = Running::start(&[
        file.to_str().unwrap(),
        "--mode",
        "realtime",
        "--speed",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let joined =
        hmas_plumbing::Run::join(std::path::Path::new(hmas_plumbing::DEFAULT_BASE), &run.id);
    let joined = joined.unwrap();
    let to = hmas_links::Outside {
        run: &joined,
        link: hmas_links::Link::Iceoryx2,
        mode: hmas_runtime::LoopMode::Realtime,
        agents: 4,
    };
    let reply = hmas_links::raise(&to, "edges", clear, std::time::Duration::from_secs(10));
    let reply = reply.unwrap();
    assert_eq!(
        reply.outcome(),
        Some(hmas_model::automaton::Outcome::Refused)
    );
    assert!(
        reply.reason().contains("U+001B at byte 0"),
        "{}",
        reply.reason()
    );
    assert!(
        !raw_control(reply.reason().as_bytes()),
        "{}",
        reply.reason()
    );
    drop(joined);
    let (status, text) = run.finish();
    assert!(status.success(), "{text}");
    let events = cat(&out, "/hmas/events");
    assert!(
        events
            .iter()
            .all(|e| !e["event"].as_str().unwrap().contains('\u{1b}')),
        "{events:?}"
    );
    // In a scenario: refused at load, the character escaped in the message.
    let text = std::fs::read_to_string(&file).unwrap();
    let hostile = dir.join("hostile.toml");
    std::fs::write(&hostile, text.replacen("\"form\"", "\"fo\\u001brm\"", 1)).unwrap();
    let o = hmas(&["check", hostile.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("U+001B"), "{err}");
    assert!(!raw_control(&o.stderr), "{err}");
}

/// A control character in a comment (a vertical tab) is what is wrong with the file, not with
/// the field before it on its line, and the message shows no raw control character.
#[test]
fn a_control_character_in_a_comment_names_no_field() {
    let dir = out_dir("edges", "comment");
    let file = dir.join("vt.toml");
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let text = text.replacen("dt = 0.001", "dt = 0.001 # a tab \u{0b} here", 1);
    assert!(text.contains('\u{0b}'), "the scenario has `dt = 0.001`");
    std::fs::write(&file, text).unwrap();
    let o = hmas(&["check", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("comment") && !err.contains("field `dt`"),
        "{err}"
    );
    assert!(!raw_control(&o.stderr), "{err}");
}

/// A tmpfs of `size` mounted at a directory of its own, unmounted when dropped; `None` (and
/// why, said) where this process cannot mount one (not root, no mount namespace).
struct Full(std::path::PathBuf);

impl Full {
    fn mount(size: &str) -> Option<Full> {
        let dir = out_dir("edges", "full").join("disk");
        std::fs::create_dir_all(&dir).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output();
        match o {
            Ok(o) if o.status.success() => Some(Full(dir)),
            Ok(o) => {
                eprintln!(
                    "SKIPPED the full disk: mount says {}",
                    String::from_utf8_lossy(&o.stderr)
                );
                None
            }
            Err(e) => {
                eprintln!("SKIPPED the full disk: no mount ({e})");
                None
            }
        }
    }
}

impl Drop for Full {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A recording onto a disk that fills up names the cause, the file, what is written and what
/// `hmas recover` keeps — and what recover then keeps is at least that. `hmas run`'s recorder
/// says the same.
#[test]
fn a_full_disk_names_the_cause_and_what_recover_keeps() {
    let Some(full) = Full::mount("2m") else {
        return;
    };
    let out = full.0.join("fig3.mcap");
    let o = hmas(&[
        "sim",
        scenario("paper-fig3.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "{err}");
    let file = out.display().to_string();
    assert!(
        err.contains(&format!("cannot write {file}: No space left on device")),
        "{err}"
    );
    assert!(err.contains("bytes of it are written"), "{err}");
    let kept: u64 = err
        .split("keeps ticks 0 to ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|k| k.parse().ok())
        .unwrap_or_else(|| panic!("no ticks kept in: {err}"));
    let fixed = out_dir("edges", "full").join("fixed.mcap");
    let o = hmas(&[
        "recover",
        out.to_str().unwrap(),
        "-o",
        fixed.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info = hmas(&["replay", "info", fixed.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let last: u64 = v["run"]["last_tick"].as_str().unwrap().parse().unwrap();
    assert!(
        last >= kept,
        "recover kept ticks 0 to {last}, fewer than the {kept} said"
    );
    std::fs::remove_file(&out).unwrap();
    let o = hmas(&[
        "run",
        scenario("paper-fig3.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "hmas-recorder: error: cannot write {file}: No space left on device"
        )) && err.contains("keeps ticks 0 to"),
        "{err}"
    );
}
