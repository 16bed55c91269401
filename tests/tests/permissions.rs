//! A live run's files are its user's alone: its directory 0700, the files hmas writes in it
//! 0600, its shared memory 0600 — all but iceoryx2's own global management segment, which
//! iceoryx2 0.10 creates 0666 whatever the config (RELIABILITY.md says what a foreign writer
//! can do with it). Run as root, the test makes an unprivileged user and shows it can neither
//! read nor write any of them, nor see the run in `hmas ps`, nor send it an event, neither with
//! `hmas event` nor through the live view (whose token is in the run's directory); elsewhere
//! that part is skipped, saying so.

use hmas_tests::{assert_nothing_left, hmas_bin, scenario, Running};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The user the test makes to stand for someone else on the machine.
const OTHER: &str = "hmas-other";

fn mode(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).unwrap().permissions().mode() & 0o7777
}

/// Every path under `dir`, depth first.
fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        out.push(p.clone());
        if p.is_dir() && !p.is_symlink() {
            walk(&p, out);
        }
    }
}

/// Runs `sh -c script` as the other user; whether it succeeded, and what it said.
fn as_other(script: &str) -> (bool, String) {
    let o = Command::new("runuser")
        .args(["-u", OTHER, "--", "sh", "-c", script])
        .output()
        .expect("runuser starts");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

/// Makes the other user if it is not there; false when this test cannot (not root).
fn other_user() -> bool {
    if !nix::unistd::geteuid().is_root() {
        return false;
    }
    let exists = Command::new("id")
        .arg(OTHER)
        .output()
        .is_ok_and(|o| o.status.success());
    exists
        || Command::new("useradd")
            .args([
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
                OTHER,
            ])
            .status()
            .is_ok_and(|s| s.success())
}

/// The environment variable that makes [`role_viewer`] connect to a live view's URL.
const VIEW_URL: &str = "HMAS_PERMISSIONS_VIEW_URL";

/// A viewer of another user (a no-op unless [`VIEW_URL`] is set): connects to the live view
/// without the run's token, calls `/hmas/event` anyway, and prints what it was answered.
#[test]
fn role_viewer() {
    let Ok(url) = std::env::var(VIEW_URL) else {
        return;
    };
    let uri = url.parse().expect("a ws:// URL");
    let req = tungstenite::ClientRequestBuilder::new(uri).with_sub_protocol("foxglove.sdk.v1");
    let (mut ws, _) = tungstenite::connect(req).expect("the live view takes viewers");
    let mut call = vec![0x02]; // Service Call Request: service 1, call 1, json.
    for v in [1u32, 1, 4] {
        call.extend_from_slice(&v.to_le_bytes());
    }
    call.extend_from_slice(br#"json{"event":"form"}"#);
    ws.send(tungstenite::Message::binary(call)).unwrap();
    loop {
        if let tungstenite::Message::Text(t) = ws.read().unwrap() {
            if t.as_str().contains("serviceCallFailure") || t.as_str().contains("Response") {
                println!("ANSWER {}", t.as_str());
                return;
            }
        }
    }
}

/// A free port of 127.0.0.1.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_runs_files_are_private_to_its_user() {
    let port = free_port();
    let live = format!("127.0.0.1:{port}");
    let run = Running::start(&[
        scenario("paper-fig3.toml").to_str().unwrap(),
        "--mode",
        "realtime",
        "--live",
        &live,
    ]);
    let root = Path::new(hmas_plumbing::DEFAULT_BASE).join(&run.id);
    let start = Instant::now();
    while !root.join("ready").join("agent-0").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the run never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(mode(&root), 0o700, "{}", root.display());
    let mut ours = Vec::new();
    walk(&root, &mut ours);
    for p in &ours {
        let name = p.file_name().unwrap().to_string_lossy();
        let iceoryx2 = name.starts_with("hmas_")
            || p.starts_with(root.join("nodes"))
            || p.starts_with(root.join("services"));
        if iceoryx2 {
            continue; // iceoryx2's own, inside the 0700 root (its directories are 0750).
        }
        let want = if p.is_dir() { 0o700 } else { 0o600 };
        assert_eq!(mode(p), want, "{}", p.display());
    }
    let prefix = format!("hmas_{}_", run.id);
    let shm: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&prefix)
        })
        .collect();
    assert!(shm.len() > 10, "{shm:?}");
    for p in &shm {
        let global = p.to_string_lossy().ends_with("global_mgmt");
        assert_eq!(
            mode(p),
            if global { 0o666 } else { 0o600 },
            "{}",
            p.display()
        );
    }
    if other_user() {
        let (ok, said) = as_other(&format!("ls {}", root.display()));
        assert!(!ok, "{OTHER} listed the run's directory: {said}");
        for p in ours.iter().filter(|p| p.is_file()).take(5) {
            let (ok, said) = as_other(&format!("cat {} >/dev/null", p.display()));
            assert!(!ok, "{OTHER} read {}: {said}", p.display());
        }
        for p in shm
            .iter()
            .filter(|p| !p.to_string_lossy().ends_with("global_mgmt"))
        {
            let (ok, said) = as_other(&format!("cat {} >/dev/null", p.display()));
            assert!(!ok, "{OTHER} read {}: {said}", p.display());
            let (ok, said) = as_other(&format!("printf x >> {}", p.display()));
            assert!(!ok, "{OTHER} wrote {}: {said}", p.display());
        }
        let hmas = hmas_bin();
        let (ok, said) = as_other(&format!("{} ps", hmas.display()));
        assert!(ok && !said.contains(&run.id), "{said}");
        let (ok, said) = as_other(&format!("{} event form --run {}", hmas.display(), run.id));
        assert!(!ok, "{said}");
        assert!(said.contains("belongs to another user"), "{said}");
        assert_eq!(said.trim().lines().count(), 1, "{said}");
        // The live view: the other user sees the run, but without the owner's token (in the
        // run's private directory) cannot raise an event through `/hmas/event`.
        let me = std::env::current_exe().unwrap();
        let viewer = format!(
            "{VIEW_URL}=ws://{live}/ {} --exact role_viewer --nocapture",
            me.display()
        );
        let (ok, said) = as_other(&viewer);
        assert!(ok, "{said}");
        assert!(
            said.contains("ANSWER") && said.contains("may not call services"),
            "{said}"
        );
    } else {
        eprintln!("SKIPPED the other-user part: not root, so no user can be made to try");
    }
    kill(Pid::from_raw(run.child.id() as i32), Signal::SIGINT).unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "{text}");
    assert_nothing_left(&id);
}
