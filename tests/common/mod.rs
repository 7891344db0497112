//! Helpers shared by the integration tests that drive the `gmlg` binary.

/// Run `gmlg ARGS`: (exit code, stdout, stderr).
pub fn gmlg(args: &[&str]) -> (i32, String, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gmlg"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}
