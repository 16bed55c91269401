//! The habits users bring from rosbag2, the mcap CLI and dora, through the real binary:
//! shell completions, `hmas ps --json`, `hmas stop`, the run id on stdout, the run's logs.

use hmas_tests::hmas;
use std::io::Write;
use std::process::{Command, Stdio};

#[test]
fn bash_completions_are_a_valid_script_that_completes_the_commands() {
    let o = hmas(&["completions", "bash"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let script = String::from_utf8_lossy(&o.stdout);
    for word in ["replay", "completions", "--out"] {
        assert!(script.contains(word), "no `{word}` in the script");
    }
    let mut bash = Command::new("bash")
        .arg("-n")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("bash starts");
    bash.stdin.take().unwrap().write_all(&o.stdout).unwrap();
    let checked = bash.wait_with_output().unwrap();
    assert!(
        checked.status.success(),
        "bash -n: {}",
        String::from_utf8_lossy(&checked.stderr)
    );
    for shell in ["zsh", "fish"] {
        let o = hmas(&["completions", shell]);
        assert!(o.status.success() && !o.stdout.is_empty(), "{shell}");
    }
    let o = hmas(&["completions", "tcsh"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("tcsh"));
}
