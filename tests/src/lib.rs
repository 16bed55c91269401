//! Shared helpers of the integration tests in `tests/tests/`: they run the real `hmas`
//! binary (built beside the test executables by `cargo build --workspace`) on the shipped
//! scenarios.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_path_buf()
}

/// A shipped scenario file.
pub fn scenario(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// The `hmas` binary of the same build profile as the running test.
pub fn hmas_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows where it runs");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("tests run from target/<profile>/deps");
    let bin = profile_dir.join("hmas");
    assert!(
        bin.exists(),
        "{} is missing: run `cargo build --workspace --bins` first (scripts/test does)",
        bin.display()
    );
    bin
}

/// Runs `hmas ARGS…` and returns its output.
pub fn hmas(args: &[&str]) -> Output {
    Command::new(hmas_bin())
        .args(args)
        .output()
        .expect("hmas starts")
}

/// One recorded message: sequence, log time, publish time and body.
pub type Recorded = (u32, u64, u64, Vec<u8>);

/// Every message on `topic` of the recording `path`, in file order (every CRC checked).
pub fn recorded(path: &std::path::Path, topic: &str) -> Vec<Recorded> {
    let rec = hmas_recorder::Recording::open(path).expect("the recording opens");
    let mut out = Vec::new();
    rec.scan(|m| {
        if m.channel.topic == topic {
            let h = m.header;
            out.push((h.sequence, h.log_time, h.publish_time, m.data.to_vec()));
        }
        Ok(())
    })
    .expect("the recording reads");
    out
}
