//! # csph
//!
//! Scene loading, the run driver and output for the `csph` binary. The physics lives in
//! [`csph_physics`], the parallel runtime in [`csph_runtime`].
//!
//! * [`scene`] — typed TOML scenes, `--set` overrides, errors with file, line and key.
//! * [`models`] — turns a scene's method choice into one monomorphised model set.
//! * [`run`] — the single-cell driver: stepping, snapshots via a writer thread, summary.
//! * [`probes`] — time histories of single particles (VISAR-style records).
//! * [`validate`] — errors against the exact solution a scene declares.
//! * [`output`] — CSV, VTK (.vtu/.pvd), JSON summary and PNG plots.
#![warn(missing_docs)]

pub mod bench;
pub mod driver;
pub mod models;
pub mod output;
pub mod parallel;
pub mod probes;
pub mod run;
pub mod scene;
pub mod validate;
