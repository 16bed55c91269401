//! Compiles `proto/hmas.proto` without protoc: protox parses it into a FileDescriptorSet (kept
//! as `hmas.fds` for the schema records of the recording), and prost-build generates the Rust
//! types from that same set (`hmas.rs`), so the messages are defined once.

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/hmas.proto");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    let fds = protox::compile(["hmas.proto"], ["proto"])?;
    std::fs::write(out.join("hmas.fds"), fds.encode_to_vec())?;
    prost_build::Config::new()
        .type_attribute(".hmas", "#[derive(serde::Serialize)]")
        .compile_fds(fds)?;
    Ok(())
}
