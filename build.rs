//! Records the git commit the binary is built from, so a run's manifest names it without
//! running git at run time (where the working directory may be any repository or none).
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/refs/heads");
    let commit = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| s.len() == 40);
    if let Some(c) = commit {
        println!("cargo:rustc-env=SPINDLE_GIT_COMMIT={c}");
    }
}
