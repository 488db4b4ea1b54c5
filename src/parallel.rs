//! The multi-cell driver: a scene run on the actor-per-Voronoi-cell runtime
//! ([`csph_runtime`]). Same models, walls and time-step rule as the single-cell driver
//! ([`crate::run`]); the particles are split into Voronoi cells, each an actor. Writes, besides
//! the usual outputs, `trace.json` (Chrome trace events: pid 0, tid = cell), `load.csv`
//! (per-cell load per balancing step), `work.csv` (per cell and window: seconds and pair
//! counts), `steps.csv` (per-step timings), `decomposition.png`
//! (2D: particles coloured by cell) and, with `checkpoint_every > 0`, `checkpoint.bin`.
//!
//! Under `mpirun` (feature `mpi`) every rank runs this driver on the same scene; rank 0 holds
//! the coordinator and the writer and alone writes outputs. With `emulate` the cells run on
//! emulated ranks over a modelled network and the run also writes `ranks.csv` (per step and
//! rank: virtual compute / wait / exchange) and `emulation.json` (predicted time per step,
//! parallel efficiency, compute shares, halo fractions).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use csph_physics::Vector;
use csph_physics::cell_stepper::BoxedStepper;
use csph_physics::diagnostics::Drift;
use csph_physics::error::PhysicsError;
use csph_physics::kernel::Kernel;
use csph_physics::scheme::PairScheme;
use csph_physics::store::Particles;
use csph_runtime::emulate::{Emulation, EmulationReport};
use csph_runtime::message::TraceEvent;
use csph_runtime::probe::ProbeSpec;
use csph_runtime::{
    CheckpointFile, DecompositionConfig, Distribution, LoadRow, MergedFrame, OutputSink, RunSpec, SinkError, Start,
    StepStat,
};

use crate::driver::snapshot::pad;
use crate::driver::{
    Checkpointed, Prepared, RunEnd, RunOptions, RunOutcome, Setup, StepperModels, dispatch_scene, finish, open_outputs,
    snapshot_of_frame,
};
use crate::models::ModelVisitor;
use crate::output::{self, OutputDir};
use crate::scene::schema::ProbeKind;
use crate::scene::{self, LoadedScene};

/// How to run in parallel.
#[derive(Clone, Debug, Default)]
pub struct ParallelOptions {
    /// Output folder, overrides, progress, no_output (as for the single-cell driver).
    pub run: RunOptions,
    /// Cells, threads, mode, σ, K, checkpoints, placement.
    pub decomposition: DecompositionConfig,
    /// Test transport: hold every halo message back this long.
    pub halo_delay: Option<Duration>,
    /// Run on emulated ranks over a modelled network (virtual-time timings).
    pub emulate: Option<Emulation>,
}

/// What a parallel run returns besides the usual outcome.
pub struct ParallelOutcome {
    /// Summary, final snapshot (ordered by id), validation.
    pub outcome: RunOutcome,
    /// Owning cell of every particle at the end (by id).
    pub cell_of: Vec<u32>,
    /// Load per balancing window.
    pub load_rows: Vec<LoadRow>,
    /// Per-step timings.
    pub step_stats: Vec<StepStat>,
    /// Probe-task scheduling delay (executor starvation).
    pub probe_delay: csph_runtime::Latency,
    /// Coordinator → cell command latency.
    pub command_latency: csph_runtime::Latency,
    /// Per-cell timelines.
    pub traces: Vec<Vec<TraceEvent>>,
    /// Final generators (padded to 3 components).
    pub generators: Vec<[f64; 3]>,
    /// Rank of every cell.
    pub rank_of: Vec<usize>,
    /// Virtual-time figures of an emulated run.
    pub emulation: Option<EmulationReport>,
}

/// Loads a scene file and runs it on the runtime.
pub fn run_parallel_file(path: &Path, opts: &ParallelOptions) -> Result<ParallelOutcome> {
    let loaded = scene::load_scene(path, &opts.run.overrides)?;
    run_parallel_loaded(&loaded, opts)
}

/// Runs an already loaded scene on the runtime.
pub fn run_parallel_loaded(loaded: &LoadedScene, opts: &ParallelOptions) -> Result<ParallelOutcome> {
    run_parallel_on_rank(loaded, opts)?.ok_or_else(|| anyhow!("this MPI rank holds no coordinator"))
}

/// Runs a loaded scene as this process's part of the job: the outcome on the rank with the
/// coordinator (the only one that writes outputs), `None` on the other MPI ranks.
pub fn run_parallel_on_rank(loaded: &LoadedScene, opts: &ParallelOptions) -> Result<Option<ParallelOutcome>> {
    let setup = Setup::new(loaded)?;
    let root = Distribution::from_environment().rank() == 0;
    let out = open_outputs(loaded, &opts.run, root)?;
    start(&setup, opts, out, None, scene_hash(&loaded.used_toml))
}

pub use crate::driver::scene_hash;

/// A parallel run that continues from a checkpoint.
#[derive(Clone, Debug)]
pub(crate) struct ResumeFrom {
    /// The checkpoint.
    pub path: PathBuf,
    /// On the checkpoint's own decomposition (bitwise the run that wrote it), else on
    /// `ParallelOptions::decomposition`, re-decomposed.
    pub exact: bool,
}

/// Continues on the runtime the run whose checkpoint is `from` (its scene `loaded`, already
/// checked to be the one that wrote it); under MPI every rank calls it, the outcome on rank 0.
pub(crate) fn resume_parallel_on_rank(
    loaded: &LoadedScene,
    opts: &ParallelOptions,
    out: Option<OutputDir>,
    from: ResumeFrom,
) -> Result<Option<ParallelOutcome>> {
    let setup = Setup::new(loaded)?;
    start(&setup, opts, out, Some(from), scene_hash(&loaded.used_toml))
}

fn start(
    setup: &Setup<'_>,
    opts: &ParallelOptions,
    out: Option<OutputDir>,
    resume: Option<ResumeFrom>,
    scene_hash: u64,
) -> Result<Option<ParallelOutcome>> {
    let ctx = Ctx {
        setup,
        opts,
        out,
        resume,
        scene_hash,
    };
    dispatch_scene(setup, ctx)
}

/// The parallel run of one model set.
struct Ctx<'a> {
    setup: &'a Setup<'a>,
    opts: &'a ParallelOptions,
    out: Option<OutputDir>,
    resume: Option<ResumeFrom>,
    /// [`scene_hash`] of the run's `used.toml`.
    scene_hash: u64,
}

impl<const D: usize> ModelVisitor<D> for Ctx<'_> {
    type Output = Result<Option<ParallelOutcome>>;
    fn visit<K: Kernel, S: PairScheme<D>>(self, kernel: K, scheme: S) -> Result<Option<ParallelOutcome>> {
        // only the stepper is built for the model set: the rest of the driver, like the
        // runtime, is compiled once per dimension
        let make = move |m: &StepperModels<D>| -> std::result::Result<BoxedStepper<D>, PhysicsError> {
            Ok(Box::new(m.build(kernel, scheme)?))
        };
        simulate_boxed::<D>(self, S::NEEDS_GRADIENTS, &make)
    }
}

/// The one place where the runtime's errors become this driver's: a run's error is prefixed
/// with the scene's file.
fn runtime_error(origin: &str, e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{origin}: {e}")
}

/// A checkpoint's error (it names its file already).
fn checkpoint_error(e: csph_runtime::CheckpointError) -> anyhow::Error {
    anyhow!("{e}")
}

/// Writes snapshots (VTU + PVD, 1D profiles) and, at the end (or at a failure), the probe
/// records on the runtime's writer thread.
struct SceneSink {
    dir: OutputDir,
    series: output::vtk::PvdSeries,
    profiles: bool,
    /// Section maps, ejecta series and fragment tables.
    extras: output::SnapshotExtras,
    probes: crate::probes::Probes,
}

/// The scene's probes for the runtime: a particle probe follows the particle nearest its
/// point at the start (the single-cell driver's choice), a point probe is resolved at every
/// record.
fn probe_specs<const D: usize>(scene: &crate::scene::schema::Scene, parts: &Particles<D>) -> Vec<ProbeSpec<D>> {
    scene
        .probes
        .iter()
        .map(|p| {
            let at = Vector::<D>::from_fn(|k, _| p.at.get(k).copied().unwrap_or(0.0));
            let material = p.material.as_ref().map(|m| scene.material_indices(m));
            let follow = match p.kind {
                ProbeKind::Particle => csph_runtime::probe::choose_followed(parts, &at, material.as_deref()),
                ProbeKind::Point => None,
            };
            ProbeSpec {
                at,
                material,
                follow,
                every: p.every,
            }
        })
        .collect()
}

impl<const D: usize> OutputSink<D> for SceneSink {
    fn snapshot(&mut self, k: usize, frame: &MergedFrame<D>) -> Result<(), SinkError> {
        let snap = snapshot_of_frame(frame);
        let name = format!("snap_{k:05}.vtu");
        output::vtk::write_vtu(self.dir.path(&name), &snap)?;
        self.series.add(snap.time, &name)?;
        if self.profiles {
            output::csv::write_profile_csv(self.dir.path(format!("profile_{k:05}.csv")), &snap)?;
        }
        self.extras.write(&self.dir, k, &snap)?;
        Ok(())
    }

    fn probe_row(&mut self, probe: usize, row: &[f64]) -> Result<(), SinkError> {
        self.probes.push_row(probe, row);
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        self.probes.write(&self.dir).map_err(|e| format!("probes: {e}").into())
    }
}

/// The index `k` of a snapshot file `snap_k.vtu`.
pub(crate) fn snapshot_index(file: &str) -> Option<usize> {
    file.strip_prefix("snap_")?.strip_suffix(".vtu")?.parse().ok()
}

/// A cell stepper factory for the scene's model set.
type MakeStepper<'a, const D: usize> =
    dyn Fn(&StepperModels<D>) -> std::result::Result<BoxedStepper<D>, PhysicsError> + 'a;

fn simulate_boxed<const D: usize>(
    ctx: Ctx<'_>,
    grads: bool,
    make: &MakeStepper<'_, D>,
) -> Result<Option<ParallelOutcome>> {
    let setup = ctx.setup;
    let scene = &setup.loaded.scene;
    let origin = &setup.origin;
    let Prepared { mut parts, models } = setup.prepare::<D>(grads)?;
    let (hourglass, stretch_h_cap) = (models.hourglass_stiffness, models.stretch_h_cap);
    let h0 = if models.stretch_anisotropic {
        parts.h.clone()
    } else {
        Vec::new()
    };
    if (hourglass > 0.0 || stretch_h_cap > 1.0)
        && let Some(sf) = parts.solid.as_mut()
    {
        // the reference positions of the hourglass control and the stretch factors, recorded
        // before the particles are distributed (they migrate with them), as the single-cell
        // driver's initialise does
        sf.enable_reference(&parts.x);
        if stretch_h_cap > 1.0 {
            sf.enable_stretch(models.stretch_anisotropic, &h0);
        }
    }
    let n_particles = parts.len();
    let probe_specs = probe_specs::<D>(scene, &parts);
    let solid_store = parts.solid.is_some();

    // snapshots the run wrote before its checkpoint (a resumed run's series lists them too)
    let mut snapshots_before = 0;
    let (start, decomposition) = match &ctx.resume {
        Some(from) => {
            let ck = CheckpointFile::<D>::open(&from.path).map_err(checkpoint_error)?;
            snapshots_before = ck.meta.state.n_out;
            if from.exact {
                let mut cfg = ck.meta.config.clone();
                cfg.threads = ctx.opts.decomposition.threads;
                cfg.checkpoint_every = ctx.opts.decomposition.checkpoint_every;
                (Start::Resume(Box::new(ck)), cfg)
            } else {
                (Start::Continue(Box::new(ck)), ctx.opts.decomposition.clone())
            }
        }
        None => (Start::Fresh(parts), ctx.opts.decomposition.clone()),
    };
    let spec = RunSpec {
        config: decomposition.clone(),
        domain: models.domain,
        t_end: scene.t_end,
        snapshot_every: scene.output.snapshot_every,
        halo_delay: ctx.opts.halo_delay,
        checkpoint_path: ctx
            .out
            .as_ref()
            .filter(|_| decomposition.checkpoint_every > 0 || ctx.opts.run.stop.is_some())
            .map(|d| d.path("checkpoint.bin")),
        probes: probe_specs,
        stop: ctx.opts.run.stop.clone(),
    };
    let sink: Box<dyn OutputSink<D>> = match &ctx.out {
        Some(dir) => Box::new(SceneSink {
            dir: dir.clone(),
            series: if ctx.resume.is_some() {
                // the snapshots before the checkpoint stay listed; later ones are written again
                let mut series = output::vtk::PvdSeries::load(dir.path("snapshots.pvd"))?;
                series.retain(|_, file| snapshot_index(file).is_some_and(|k| k < snapshots_before));
                series
            } else {
                output::vtk::PvdSeries::new(dir.path("snapshots.pvd"))
            },
            profiles: scene.output.profiles && D == 1,
            extras: output::SnapshotExtras::new(dir, scene, ctx.resume.is_some(), snapshots_before)?,
            probes: crate::probes::Probes::of(scene, D, solid_store),
        }),
        None => Box::new(csph_runtime::NoOutput),
    };
    tracing::info!(scene = %origin, particles = n_particles, cells = decomposition.cells, threads = decomposition.threads, "parallel run starts");
    let distribution = match &ctx.opts.emulate {
        Some(e) => {
            if Distribution::from_environment().is_mpi() {
                bail!("--emulate-ranks runs every rank in one process: do not start it under mpirun");
            }
            Distribution::Emulated(e.clone())
        }
        None => Distribution::from_environment(),
    };
    let res = csph_runtime::run_distributed_boxed(
        &spec,
        start,
        &|| make(&models),
        grads,
        sink,
        &distribution,
        ctx.scene_hash,
    )
    .map_err(|e| runtime_error(origin, e))?;
    let Some(res) = res else {
        tracing::info!(rank = distribution.rank(), "this rank's cells finished");
        return Ok(None);
    };
    if let Some(why) = res.interrupted {
        // the checkpoint holds the run so far (its steps, load history, probe records); the
        // probe files were written by the sink as far as the run went
        let dir = ctx.out.as_ref().map(|d| d.root().to_path_buf()).unwrap_or_default();
        return Err(Checkpointed {
            why,
            step: res.steps,
            time: res.time,
            checkpoint: spec.checkpoint_path.clone().unwrap_or_default(),
            dir,
        }
        .into());
    }

    let compute: f64 = res.step_stats.iter().map(|s| s.compute_sum_s).sum();
    let mut extra = serde_json::Map::new();
    extra.insert("cells".into(), decomposition.cells.into());
    if let Some(w) = res.end_totals.as_ref().map(|t| t.work).filter(|&w| w != 0.0) {
        // the pistons' work on the matter (the energy balance is E = E0 + W)
        extra.insert("wall_work".into(), w.into());
    }
    extra.insert("decomposition".into(), serde_json::to_value(&decomposition)?);
    extra.insert("rebuilds".into(), res.rebuilds.into());
    extra.insert("redos".into(), res.redos.into());
    extra.insert("band_rounds".into(), res.band_rounds.into());
    extra.insert("late_rebuilds".into(), res.late_rebuilds.into());
    extra.insert(
        "compute_utilisation".into(),
        (compute / (res.wall_s * decomposition.threads as f64).max(1e-12)).into(),
    );
    extra.insert("probe_delay_median_s".into(), res.probe_delay.median_s.into());
    extra.insert("probe_delay_p99_s".into(), res.probe_delay.p99_s.into());
    extra.insert("command_latency_median_s".into(), res.command_latency.median_s.into());
    let o = &res.overlap;
    extra.insert(
        "overlap".into(),
        serde_json::json!({
            "exchange": decomposition.exchange.name(),
            "comm_s": o.comm_s,
            "hidden_s": o.hidden_s,
            "hidden_fraction": o.hidden_fraction(),
            "exposed_wait_s": o.exposed_wait_s,
            "inner_s": o.inner_s,
            "boundary_s": o.boundary_s,
            "inner_fraction": o.inner_fraction(),
            "exchanges": o.exchanges,
        }),
    );
    let ranks = res.rank_of.iter().copied().max().map(|r| r + 1).unwrap_or(1);
    extra.insert("ranks".into(), ranks.into());
    if let Some(em) = &res.emulation {
        extra.insert("emulation".into(), emulation_summary(em));
    }
    let end = RunEnd {
        dim: D,
        snapshot: snapshot_of_frame(&res.final_state),
        n_particles,
        steps: res.steps,
        wall_s: res.wall_s,
        time: res.time,
        drift: match (&res.start_totals, &res.end_totals) {
            (Some(a), Some(b)) => Drift::between(a, b),
            _ => Drift::default(),
        },
        threads: decomposition.threads,
        // particle-steps where the compatible energy update was held at its floor (all cells)
        energy_floored: res.end_totals.as_ref().map_or(0, |t| t.energy_floored),
        extra,
    };
    let outcome = finish(
        setup,
        ctx.out.as_ref(),
        end,
        |dir, _| write_runtime_outputs(dir, &res),
        |dir, snap| {
            if D == 2 {
                let xs: Vec<f64> = snap.x.iter().map(|x| x[0]).collect();
                let ys: Vec<f64> = snap.x.iter().map(|x| x[1]).collect();
                let cells: Vec<f64> = res.final_state.cell.iter().map(|&c| c as f64).collect();
                let title = format!("{} cells ({:?})", decomposition.cells, decomposition.mode);
                output::optional_output(
                    "decomposition.png",
                    output::plot::scatter_2d(
                        dir.path("decomposition.png"),
                        &title,
                        &xs,
                        &ys,
                        &cells,
                        output::plot::ColourMode::Categorical,
                    ),
                );
            }
        },
    )?;
    Ok(Some(ParallelOutcome {
        rank_of: res.rank_of.clone(),
        emulation: res.emulation.clone(),
        cell_of: res.final_state.cell.clone(),
        load_rows: res.load_rows,
        step_stats: res.step_stats,
        probe_delay: res.probe_delay,
        command_latency: res.command_latency,
        traces: res.traces,
        generators: res.generators.iter().map(pad).collect(),
        outcome,
    }))
}

/// The runtime's own outputs: `trace.json`, `load.csv`, `work.csv`, `steps.csv` and, on
/// emulated ranks, `ranks.csv` and `emulation.json`.
fn write_runtime_outputs<const D: usize>(dir: &OutputDir, res: &csph_runtime::RunResult<D>) -> Result<()> {
    output::write_atomic(
        dir.path("trace.json"),
        csph_runtime::output::trace_json(&res.traces).as_bytes(),
    )?;
    output::write_atomic(
        dir.path("load.csv"),
        csph_runtime::output::load_csv(&res.load_rows).as_bytes(),
    )?;
    output::write_atomic(
        dir.path("work.csv"),
        csph_runtime::output::work_csv(&res.load_rows).as_bytes(),
    )?;
    output::write_atomic(dir.path("steps.csv"), steps_csv(&res.step_stats).as_bytes())?;
    if let Some(em) = &res.emulation {
        output::write_atomic(dir.path("ranks.csv"), em.ranks_csv().as_bytes())?;
        let mut js = emulation_summary(em);
        js["rank_of"] = serde_json::to_value(&em.rank_of)?;
        js["moves"] = serde_json::to_value(em.moves)?;
        js["moved_bytes"] = serde_json::to_value(em.moved_bytes)?;
        output::write_atomic(
            dir.path("emulation.json"),
            serde_json::to_string_pretty(&js)?.as_bytes(),
        )?;
    }
    Ok(())
}

/// `steps.csv`: the per-step timings.
fn steps_csv(stats: &[StepStat]) -> String {
    let header = [
        "step",
        "wall_s",
        "compute_sum_s",
        "compute_max_s",
        "wait_sum_s",
        "exchange_sum_s",
        "rebuild",
        "command_latency_max_s",
        "late",
    ]
    .map(String::from);
    let rows = stats.iter().map(|s| {
        [
            s.step.to_string(),
            format!("{:e}", s.wall_s),
            format!("{:e}", s.compute_sum_s),
            format!("{:e}", s.compute_max_s),
            format!("{:e}", s.wait_sum_s),
            format!("{:e}", s.exchange_sum_s),
            (s.rebuild as u8).to_string(),
            format!("{:e}", s.command_latency_max_s),
            (s.late as u8).to_string(),
        ]
    });
    output::csv::csv_text(std::iter::once(header).chain(rows))
}

/// The headline figures of an emulated run: predicted seconds per step, parallel efficiency
/// and compute / wait / exchange shares over the first and the last tenth of the steps (at
/// least one step each), and the halo fractions.
pub fn emulation_summary(em: &EmulationReport) -> serde_json::Value {
    let n = em.steps.iter().filter(|s| s.step > 0).count();
    let k = (n / 10).max(1).min(n.max(1));
    let first = 0..k;
    let last = n.saturating_sub(k)..n;
    let (c0, w0, x0) = em.shares(first.clone());
    let (c1, w1, x1) = em.shares(last.clone());
    let mean = |r: std::ops::Range<usize>| {
        let v: Vec<f64> = em.steps.iter().filter(|s| s.step > 0).map(|s| s.time_s).collect();
        let sel = &v[r.start.min(v.len())..r.end.min(v.len())];
        if sel.is_empty() {
            0.0
        } else {
            sel.iter().sum::<f64>() / sel.len() as f64
        }
    };
    // the coordinator's own CPU per step: plain and rebuild steps apart (median, max)
    let coord = |rebuild: bool| {
        let mut v: Vec<f64> = em
            .steps
            .iter()
            .filter(|s| s.step > 0 && s.rebuild == rebuild)
            .map(|s| s.coordinator_s)
            .collect();
        v.sort_by(f64::total_cmp);
        let median = v.get(v.len() / 2).copied().unwrap_or(0.0);
        (median, v.last().copied().unwrap_or(0.0))
    };
    let (co_plain, co_plain_max) = coord(false);
    let (co_rebuild, co_rebuild_max) = coord(true);
    serde_json::json!({
        "ranks": em.ranks,
        "cells": em.cells,
        "coordinator_s_plain_median": co_plain,
        "coordinator_s_plain_max": co_plain_max,
        "coordinator_s_rebuild_median": co_rebuild,
        "coordinator_s_rebuild_max": co_rebuild_max,
        "network": em.network,
        "steps": n,
        "time_per_step_s": em.time_per_step(0),
        "time_per_step_first_s": mean(first.clone()),
        "time_per_step_last_s": mean(last.clone()),
        "efficiency": em.efficiency(0..n),
        "efficiency_first": em.efficiency(first),
        "efficiency_last": em.efficiency(last),
        "compute_share_first": c0,
        "wait_share_first": w0,
        "exchange_share_first": x0,
        "compute_share_last": c1,
        "wait_share_last": w1,
        "exchange_share_last": x1,
        "halo_fraction_start": em.halo_fraction_start,
        "halo_fraction_end": em.halo_fraction_end,
    })
}
