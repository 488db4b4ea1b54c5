//! `csph resume DIR`: a run continued from the checkpoint in its output folder, by either
//! driver, on any decomposition.
//!
//! The checkpoint is checked first: its format version, and its scene fingerprint against
//! the folder's `used.toml` (a checkpoint of another run, or a scene changed since, is
//! refused). Then the driver and the decomposition are chosen:
//!
//! * by default the run goes on as it was: a single-cell run on the single-cell driver, a
//!   parallel run on its own cells (bitwise the uninterrupted run in both cases);
//! * `--cells N` (or `--emulate-ranks`, or `mpirun -np M`) puts it on N cells of the runtime:
//!   the particles are gathered, ordered by id and decomposed afresh, and the run state
//!   (time, step, snapshots, probes, start totals, step and load histories) carries over;
//! * `--single-cell` puts a parallel run on the single-cell driver.
//!
//! A run on emulated ranks goes on on the same emulated ranks and network (its `ranks.csv`
//! and `emulation.json` cover every step), unless `--emulate-ranks`, MPI or `--single-cell`
//! says otherwise.
//!
//! A re-decomposed run equals the uninterrupted one to the decomposition-invariance
//! tolerance (the order of the pair sums changes, nothing else).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use csph_runtime::emulate::Emulation;
use csph_runtime::stop::StopRule;
use csph_runtime::{Checkpoint, CheckpointDriver, Distribution};

use crate::driver::{RunOptions, RunOutcome, scene_hash};
use crate::output::OutputDir;
use crate::parallel::{ParallelOptions, ParallelOutcome, ResumeFrom, resume_parallel_on_rank};
use crate::scene;

/// How to continue.
#[derive(Clone, Debug, Default)]
pub struct ResumeOptions {
    /// Worker threads of the runtime (default: as stored).
    pub threads: Option<usize>,
    /// Cells of the runtime (default: as stored; a single-cell run stays single-cell).
    pub cells: Option<usize>,
    /// Continue on the single-cell driver.
    pub single_cell: bool,
    /// Run the cells on emulated ranks.
    pub emulate: Option<Emulation>,
    /// Steps between checkpoints (default: as stored).
    pub checkpoint_every: Option<u64>,
    /// When to stop early again with a checkpoint.
    pub stop: Option<StopRule>,
    /// Write no files (tests).
    pub no_output: bool,
}

/// What a resumed run returns.
pub enum Resumed {
    /// It ran on the single-cell driver.
    SingleCell(Box<RunOutcome>),
    /// It ran on the runtime.
    Parallel(Box<ParallelOutcome>),
    /// An MPI rank without the coordinator: its cells finished.
    OtherRank,
}

impl Resumed {
    /// The run's outcome (`None` on an MPI rank without the coordinator).
    pub fn outcome(&self) -> Option<&RunOutcome> {
        match self {
            Resumed::SingleCell(o) => Some(o.as_ref()),
            Resumed::Parallel(p) => Some(&p.outcome),
            Resumed::OtherRank => None,
        }
    }

    /// The runtime's outcome; an error for a run that went on the single-cell driver.
    pub fn into_parallel(self) -> Result<ParallelOutcome> {
        match self {
            Resumed::Parallel(p) => Ok(*p),
            Resumed::SingleCell(_) => bail!("the run went on on the single-cell driver"),
            Resumed::OtherRank => bail!("this MPI rank holds no coordinator"),
        }
    }

    /// The single-cell driver's outcome; an error for a run that went on the runtime.
    pub fn into_single_cell(self) -> Result<RunOutcome> {
        match self {
            Resumed::SingleCell(o) => Ok(*o),
            _ => bail!("the run went on on the runtime"),
        }
    }
}

/// [`resume`] on the runtime with `threads` (as stored when `None`): the parallel outcome.
pub fn resume_parallel(dir: &Path, threads: Option<usize>, no_output: bool) -> Result<ParallelOutcome> {
    let opts = ResumeOptions {
        threads,
        no_output,
        ..Default::default()
    };
    resume(dir, &opts)?.into_parallel()
}

/// Continues the run whose outputs (its `used.toml` and `checkpoint.bin`) are in `dir`.
pub fn resume(dir: &Path, opts: &ResumeOptions) -> Result<Resumed> {
    let used = dir.join("used.toml");
    let text =
        std::fs::read_to_string(&used).with_context(|| format!("{}: cannot read the run's scene", used.display()))?;
    let loaded = scene::parse_scene(&text, &used.display().to_string(), &[])?;
    let ck = dir.join("checkpoint.bin");
    if !ck.exists() {
        bail!(
            "{}: no checkpoint (run with --checkpoint-every N, --time-limit or under a signal first)",
            ck.display()
        );
    }
    let head = Checkpoint::<1>::peek(&ck).map_err(|e| anyhow::anyhow!("{e}"))?;
    let hash = scene_hash(&text);
    if head.scene != hash {
        bail!(
            "{}: the checkpoint does not belong to {} (scene fingerprints {:016x} and {hash:016x}): \
             it was written by a run of another scene, or used.toml was changed since; resume refuses \
             to continue one run under another's scene",
            ck.display(),
            used.display(),
            head.scene
        );
    }
    if let Some(t) = opts.threads
        && (t == 0 || t > csph_runtime::MAX_THREADS)
    {
        bail!(
            "--threads {t}: must be in 1..={} (each worker is an OS thread)",
            csph_runtime::MAX_THREADS
        );
    }
    if opts.cells == Some(0) {
        bail!("--cells 0: a run needs at least one cell");
    }
    let env = Distribution::from_environment();
    let ranks = env.ranks();
    // a run on emulated ranks goes on on them (its ranks.csv and emulation.json continue),
    // unless other ranks, real ones or the single-cell driver are asked for
    let emulate = match &opts.emulate {
        Some(e) => Some(e.clone()),
        None if ranks == 1 && !opts.single_cell => head.emulation.clone(),
        None => None,
    };
    let single_cell = opts.single_cell
        || (head.driver == CheckpointDriver::SingleCell
            && opts.cells.is_none()
            && emulate.is_none()
            && opts.threads.is_none()
            && ranks == 1);
    let run = RunOptions {
        out: dir.to_path_buf(),
        no_output: opts.no_output,
        checkpoint_every: opts.checkpoint_every.unwrap_or(head.config.checkpoint_every),
        stop: opts.stop.clone(),
        ..Default::default()
    };
    let root = env.rank() == 0;
    let out = if opts.no_output || !root {
        None
    } else {
        Some(OutputDir::create(dir)?)
    };
    if single_cell {
        if ranks > 1 || opts.cells.is_some() || opts.emulate.is_some() {
            bail!("--single-cell runs on one process and one cell: drop --cells, --emulate-ranks and mpirun");
        }
        return crate::run::resume_loaded(&loaded, &run, &ck, out).map(|o| Resumed::SingleCell(Box::new(o)));
    }
    let mut decomposition = head.config.clone();
    if head.driver == CheckpointDriver::SingleCell {
        // a single-cell run's stored decomposition is one cell on one thread
        decomposition.cells = emulate.as_ref().map(|e| e.ranks).unwrap_or(ranks);
    }
    if let Some(c) = opts.cells {
        decomposition.cells = c;
    } else if let Some(e) = &emulate {
        decomposition.cells = decomposition.cells.max(e.ranks);
    }
    if decomposition.cells < ranks {
        bail!(
            "{ranks} MPI ranks for {} cells: give --cells N with N ≥ {ranks}",
            decomposition.cells
        );
    }
    if let Some(t) = opts.threads {
        decomposition.threads = t;
    }
    decomposition.checkpoint_every = run.checkpoint_every;
    let exact = head.driver == CheckpointDriver::Runtime && decomposition.cells == head.config.cells;
    let popts = ParallelOptions {
        run,
        decomposition,
        halo_delay: None,
        emulate,
    };
    let from = ResumeFrom {
        path: PathBuf::from(&ck),
        exact,
    };
    Ok(match resume_parallel_on_rank(&loaded, &popts, out, from)? {
        Some(p) => Resumed::Parallel(Box::new(p)),
        None => Resumed::OtherRank,
    })
}
