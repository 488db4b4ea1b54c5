//! What the two drivers share: one set-up, one time-step schedule, one finish.
//!
//! A run is three phases, and only the middle one differs between the drivers:
//!
//! 1. [`setup`]: the scene's materials, initial particles and method choice ([`Setup`]), the
//!    output folder with `used.toml` ([`open_outputs`]), and for the chosen dimension the
//!    particle store, walls and the one complete description of a stepper,
//!    [`StepperModels`], through which every `[method]` key reaches the stepper.
//! 2. Stepping: the single-cell driver ([`crate::run`]) runs one stepper in a loop under the
//!    [`schedule::Schedule`]; the parallel driver ([`crate::parallel`]) hands the same set-up
//!    to the runtime ([`csph_runtime::run_distributed_boxed`]), whose coordinator applies the
//!    same rules.
//! 3. [`finish()`]: validation against `[exact]`, `summary.json`, `final.csv` and the final
//!    profile, the driver's own late outputs, the pictures, and the exit status (a failed
//!    comparison or an energy drift past its limit fails the run, its outputs kept).
//!
//! [`snapshot`] copies particle stores and merged frames into output snapshots.

pub mod finish;
pub mod schedule;
pub mod setup;
pub mod snapshot;

use std::path::PathBuf;

use anyhow::{Result, anyhow, bail};
use csph_runtime::stop::{Interrupt, StopRule};

use crate::models::{ModelVisitor, dispatch};
use crate::output::Snapshot;
use crate::output::summary::Summary;
use crate::validate::ValidationReport;

pub use finish::{RunEnd, check_energy_drift, finish};
pub use setup::{
    Prepared, Setup, StepperModels, count_particles, method_choice, open_outputs, resolve_materials, resolve_solids,
    scene_walls,
};
pub use snapshot::{add_solid_fields, snapshot_of, snapshot_of_frame};

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output folder (created).
    pub out: PathBuf,
    /// `dotted.key=value` overrides.
    pub overrides: Vec<String>,
    /// Show a progress bar (only when stderr is a terminal).
    pub progress: bool,
    /// Write no files at all (tests and benchmarks that only need the numbers).
    pub no_output: bool,
    /// Steps between checkpoints (`checkpoint.bin` in the output folder; 0: none).
    pub checkpoint_every: u64,
    /// When to stop early with a checkpoint: a signal, a wall-clock budget
    /// ([`csph_runtime::stop`]); the run then ends with the error [`Checkpointed`].
    pub stop: Option<StopRule>,
}

/// A run that stopped before its end with a checkpoint to resume from (a signal asked for
/// it, or its wall-clock budget ran out): the "error" both drivers return then, which the
/// command line turns into the exit status [`csph_runtime::stop::EXIT_CHECKPOINTED`].
#[derive(Debug, Clone, thiserror::Error)]
#[error(
    "{why} stopped the run at step {step}, t = {time:e}: checkpoint written to {}; continue with `csph resume {}`",
    checkpoint.display(),
    dir.display()
)]
pub struct Checkpointed {
    /// What asked for the stop.
    pub why: Interrupt,
    /// Steps completed.
    pub step: u64,
    /// Time reached.
    pub time: f64,
    /// The checkpoint.
    pub checkpoint: PathBuf,
    /// The run's output folder.
    pub dir: PathBuf,
}

/// The fingerprint (FNV-1a, 64 bits) of a run's `used.toml` text: every checkpoint stores it,
/// and a resume refuses a checkpoint whose fingerprint is not that of the folder's
/// `used.toml` (the two then belong to different runs).
pub fn scene_hash(used_toml: &str) -> u64 {
    used_toml.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// What a finished run returns.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The summary also written to `summary.json`.
    pub summary: Summary,
    /// Final particle state, ordered by particle id.
    pub snapshot: Snapshot,
    /// Errors against the scene's exact solution, when it declares one.
    pub validation: Option<ValidationReport>,
}

/// Runs `visitor` for the scene's dimension and model set: one monomorphised call
/// ([`dispatch`]) per dimension 1, 2 or 3.
pub fn dispatch_scene<V, R>(setup: &Setup<'_>, visitor: V) -> Result<R>
where
    V: ModelVisitor<1, Output = Result<R>> + ModelVisitor<2, Output = Result<R>> + ModelVisitor<3, Output = Result<R>>,
{
    let choice = setup.choice;
    let unsupported = || anyhow!("unsupported method {choice:?}");
    match setup.loaded.scene.dimension {
        1 => dispatch::<1, _>(&choice, visitor).ok_or_else(unsupported)?,
        2 => dispatch::<2, _>(&choice, visitor).ok_or_else(unsupported)?,
        3 => dispatch::<3, _>(&choice, visitor).ok_or_else(unsupported)?,
        d => bail!("{}: dimension {d} is not 1, 2 or 3", setup.loaded.path.display()),
    }
}
