//! Helpers shared by the integration tests that run bundled scenes through the whole driver.

use csph::run::{RunOptions, RunOutcome, run_loaded};
use csph::scene::load_scene;
use std::path::Path;
use std::process::{Command, Output};

#[path = "../support/final_csv.rs"]
pub mod final_csv;

/// Runs `inputs/<scene>` with `--set`-style overrides through the single-cell driver, writing
/// no output; a scene or run error fails the test with the scene, overrides and message.
pub fn run_bundled(scene: &str, overrides: &[&str]) -> RunOutcome {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs").join(scene);
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let loaded = load_scene(&path, &overrides).unwrap_or_else(|e| panic!("{scene}: {e}"));
    run_loaded(
        &loaded,
        &RunOptions {
            no_output: true,
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{scene} {overrides:?}: {e:#}"))
}

/// Runs the `csph` binary with `args` in the repository root (log level `warn`).
pub fn csph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_csph"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("the csph binary runs")
}

/// A run's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
