//! The single-cell driver: one particle store, one stepper, a writer thread for output.
//!
//! The set-up and the finish are the shared ones ([`crate::driver`]); what is this driver's
//! own is the loop `dt = max_dt → step → (snapshot?)` until `t_end`
//! ([`crate::driver::schedule::Schedule`]). Output is handed to a writer thread (the
//! original's "master process" role), so the compute path never waits on disk; every file is
//! written atomically, so a run that fails mid-way leaves what it already wrote intact and
//! reports the step, cell and particle.

use std::io::IsTerminal;
use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Result, anyhow, bail};
use csph_physics::diagnostics::{Drift, Totals};
use csph_physics::kernel::Kernel;
use csph_physics::scheme::PairScheme;

use csph_physics::Vector;
use csph_physics::stepper::{BuildState, Stepper, StepperStats};
use csph_physics::store::Particles;
use csph_runtime::config::DecompositionConfig;
use csph_runtime::message::{CoordinatorState, ParticleBatch, StepCommand};
use csph_runtime::stop::StepPace;
use csph_runtime::{Checkpoint, CheckpointDriver};

use crate::driver::schedule::Schedule;
use crate::driver::{Checkpointed, Prepared, RunEnd, Setup, dispatch_scene, finish, open_outputs, snapshot_of};
use crate::models::ModelVisitor;
use crate::output::{self, OutputDir, Snapshot};
use crate::scene::{self, LoadedScene};

pub use crate::driver::{RunOptions, RunOutcome, count_particles};

/// Loads a scene file and runs it.
pub fn run_file(path: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let loaded = scene::load_scene(path, &opts.overrides)?;
    run_loaded(&loaded, opts)
}

/// Runs an already loaded scene.
pub fn run_loaded(loaded: &LoadedScene, opts: &RunOptions) -> Result<RunOutcome> {
    let out = open_outputs(loaded, opts, true)?;
    simulate_loaded(loaded, opts, out, None)
}

/// Continues on the single-cell driver the run whose checkpoint is `checkpoint` (a scene
/// already checked to be the one that wrote it, `out` its output folder): bitwise the
/// uninterrupted run when a single-cell run wrote it, else from the runtime's particles
/// gathered in one store (to the decomposition-invariance tolerance).
pub fn resume_loaded(
    loaded: &LoadedScene,
    opts: &RunOptions,
    checkpoint: &Path,
    out: Option<OutputDir>,
) -> Result<RunOutcome> {
    simulate_loaded(loaded, opts, out, Some(checkpoint))
}

/// The single-cell run of `loaded`, from the start or from a checkpoint.
fn simulate_loaded(
    loaded: &LoadedScene,
    opts: &RunOptions,
    out: Option<OutputDir>,
    from: Option<&Path>,
) -> Result<RunOutcome> {
    let setup = Setup::new(loaded)?;
    dispatch_scene(
        &setup,
        Simulate {
            setup: &setup,
            opts,
            out,
            from,
        },
    )
}

/// The single-cell run of one model set.
struct Simulate<'a> {
    setup: &'a Setup<'a>,
    opts: &'a RunOptions,
    out: Option<OutputDir>,
    /// The checkpoint the run continues from.
    from: Option<&'a Path>,
}

impl<const D: usize> ModelVisitor<D> for Simulate<'_> {
    type Output = Result<RunOutcome>;
    fn visit<K: Kernel, S: PairScheme<D>>(self, kernel: K, scheme: S) -> Result<RunOutcome> {
        simulate::<D, K, S>(self, kernel, scheme)
    }
}

enum Job<const D: usize> {
    Snapshot(Snapshot, usize),
    Checkpoint(Box<Checkpoint<D>>),
}

/// Where a run starts: time, schedule, totals at t = 0, and the next step's size (a
/// continued run's first step is the one its checkpoint decided).
struct Begin<const D: usize> {
    t: f64,
    schedule: Schedule,
    start: Totals<D>,
    first_dt: Option<f64>,
    /// Wall seconds of the jobs before this one.
    wall_before: f64,
}

fn simulate<const D: usize, K: Kernel, S: PairScheme<D>>(
    ctx: Simulate<'_>,
    kernel: K,
    scheme: S,
) -> Result<RunOutcome> {
    let setup = ctx.setup;
    let scene = &setup.loaded.scene;
    let origin = &setup.origin;
    let Prepared { mut parts, models } = setup.prepare::<D>(S::NEEDS_GRADIENTS)?;
    let mut stepper = models.build(kernel, scheme).map_err(|e| anyhow!("{origin}: {e}"))?;
    let mut probes = crate::probes::Probes::of(scene, D, parts.solid.is_some());
    let t_end = scene.t_end;
    let begin = match ctx.from {
        None => {
            stepper
                .initialise(&mut parts)
                .map_err(|e| anyhow!("{origin}: initial state (cell 0): {e}"))?;
            probes.record(&parts, 0.0, true);
            Begin {
                t: 0.0,
                schedule: Schedule::new(t_end, scene.output.snapshot_every),
                start: Totals::of(&parts, &stepper.walls),
                first_dt: None,
                wall_before: 0.0,
            }
        }
        Some(path) => {
            // the followed particles are chosen on the initial state, as in the first run
            probes.record(&parts, 0.0, true);
            let ck = Checkpoint::<D>::read(path).map_err(|e| anyhow!("{e}"))?;
            let st = &ck.state;
            probes.restore(&st.probe_rows, &st.probe_next);
            let build = match (ck.driver, &ck.stepper, ck.cells.as_slice()) {
                (CheckpointDriver::SingleCell, Some(b), [cell]) => {
                    parts = cell.to_particles(S::NEEDS_GRADIENTS);
                    b.clone()
                }
                _ => {
                    // the runtime's cells gathered; the list is built at the first step
                    parts = ck.gathered(S::NEEDS_GRADIENTS);
                    BuildState {
                        x: Vec::new(),
                        h: Vec::new(),
                        frame_v: Vector::<D>::zeros(),
                        frame_u: Vector::<D>::zeros(),
                        stats: StepperStats {
                            steps: st.step,
                            rebuilds: st.rebuilds,
                            wall_work: st.last_totals.map_or(0.0, |t| t.work),
                            ..Default::default()
                        },
                        failures: 0,
                    }
                }
            };
            stepper
                .restore(&parts, &build)
                .map_err(|e| anyhow!("{origin}: the state of {} (cell 0): {e}", path.display()))?;
            let start = st
                .start_totals
                .ok_or_else(|| anyhow!("{}: the checkpoint has no start totals", path.display()))?;
            Begin {
                t: st.t,
                schedule: Schedule::resume(t_end, scene.output.snapshot_every, st.next_out, st.n_out),
                start,
                first_dt: st.next.as_ref().map(|c| c.dt),
                wall_before: st.wall_s,
            }
        }
    };
    let start = begin.start;
    let checkpoint_path = ctx
        .out
        .as_ref()
        .filter(|_| ctx.opts.checkpoint_every > 0 || ctx.opts.stop.is_some())
        .map(|d| d.path("checkpoint.bin"));
    let scene_fingerprint = crate::driver::scene_hash(&setup.loaded.used_toml);

    // writer thread: snapshots and checkpoints are written off the compute path
    let (tx, rx) = mpsc::sync_channel::<Job<D>>(2);
    let snapshots_before = begin.schedule.snapshots();
    let resumed = ctx.from.is_some();
    let writer = ctx.out.clone().map(|dir| {
        let profiles = scene.output.profiles && D == 1;
        let extras = output::SnapshotExtras::new(&dir, scene, resumed, snapshots_before);
        let (ckpt, rule) = (checkpoint_path.clone(), ctx.opts.stop.clone());
        std::thread::spawn(move || -> Result<()> {
            let pvd = dir.path("snapshots.pvd");
            let mut series = if resumed && pvd.exists() {
                // the snapshots before the checkpoint stay listed; later ones are written again
                let mut series = output::vtk::PvdSeries::load(&pvd)?;
                series.retain(|_, file| crate::parallel::snapshot_index(file).is_some_and(|k| k < snapshots_before));
                series
            } else {
                output::vtk::PvdSeries::new(pvd)
            };
            let mut extras = extras?;
            for job in rx {
                match job {
                    Job::Snapshot(snap, k) => {
                        let name = format!("snap_{k:05}.vtu");
                        output::vtk::write_vtu(dir.path(&name), &snap)?;
                        series.add(snap.time, &name)?;
                        if profiles {
                            output::csv::write_profile_csv(dir.path(format!("profile_{k:05}.csv")), &snap)?;
                        }
                        extras.write(&dir, k, &snap)?;
                    }
                    Job::Checkpoint(ck) => {
                        if let Some(p) = &ckpt {
                            let t0 = Instant::now();
                            ck.write(p).map_err(|e| anyhow!("{e}"))?;
                            if let Some(r) = &rule {
                                r.record_checkpoint(t0.elapsed().as_secs_f64());
                            }
                        }
                    }
                }
            }
            Ok(())
        })
    });

    let Begin {
        mut t,
        mut schedule,
        mut first_dt,
        wall_before,
        ..
    } = begin;
    let bar = (ctx.opts.progress && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% {msg} ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let n = parts.len() as f64;
    tracing::info!(scene = %origin, particles = parts.len(), method = %setup.choice.label(), "run starts");
    let wall0 = Instant::now();
    let cpu0 = crate::bench::thread_cpu_and_wait();
    let mut failure = None;
    let mut writer_stopped = false;
    // the next step's size when it was taken from the predicted state (pipelined dt)
    let mut predicted: Option<(f64, usize)> = None;
    let ce = ctx.opts.checkpoint_every;
    let first_step = stepper.stats.steps;
    let mut pace = StepPace::default();
    let mut interrupted = None;
    loop {
        if let Some(k) = schedule.snapshot_due(t) {
            // a writer that stopped has failed: its error (the real cause) is reported below
            if writer.is_some()
                && tx
                    .send(Job::Snapshot(snapshot_of(&parts, t, stepper.stats.steps), k))
                    .is_err()
            {
                writer_stopped = true;
                break;
            }
        }
        if schedule.finished(t) {
            break;
        }
        let dt = match first_dt.take() {
            // the step the checkpoint decided
            Some(dt) => dt,
            None => {
                let (dt_max, limiter) = predicted.take().unwrap_or_else(|| stepper.max_dt(&parts));
                let dt = schedule.step_size(t, dt_max);
                if schedule.collapsed(dt) {
                    failure = Some(anyhow!(
                        "time step collapsed to {dt:e} at step {}, t = {t:e} (cell 0, particle {})",
                        stepper.stats.steps,
                        parts.id[limiter]
                    ));
                    break;
                }
                dt
            }
        };
        // a checkpoint before this step: every `ce` steps, and before an early stop (a
        // signal, the budget), after at least one step of this run
        let steps = stepper.stats.steps;
        let why = ctx
            .opts
            .stop
            .as_ref()
            .filter(|_| steps > first_step)
            .and_then(|r| r.check(&pace));
        if (why.is_some() || (ce > 0 && steps > first_step && steps % ce == 0)) && checkpoint_path.is_some() {
            let ck = serial_checkpoint(
                &parts,
                &stepper,
                &schedule,
                (t, dt),
                &start,
                &probes,
                scene_fingerprint,
                ce,
                wall_before + wall0.elapsed().as_secs_f64(),
            );
            if tx.send(Job::Checkpoint(Box::new(ck))).is_err() {
                writer_stopped = true;
                break;
            }
        }
        if let Some(w) = why {
            tracing::info!(step = steps, t, "{w} asked for a checkpoint: the run stops");
            interrupted = Some(w);
            break;
        }
        // the run's clock places the moving walls (a resumed run's included)
        stepper.set_time(t);
        let res = if stepper.config.pipelined_dt {
            stepper
                .step_predicting_dt(&mut parts, dt)
                .map(|next| predicted = Some(next))
        } else {
            stepper.step(&mut parts, dt)
        };
        if let Err(e) = res {
            failure = Some(anyhow!("step {} at t = {t:e}, cell 0: {e}", stepper.stats.steps));
            break;
        }
        t += dt;
        pace.tick();
        if !probes.is_empty() {
            probes.record(&parts, t, false);
        }
        if let Some(b) = &bar {
            let el = wall0.elapsed().as_secs_f64();
            b.set_position((1000.0 * t / t_end) as u64);
            b.set_message(format!(
                "step {} t={t:.4e} {:.3e} particle-steps/s",
                stepper.stats.steps,
                n * (stepper.stats.steps - first_step) as f64 / el.max(1e-9)
            ));
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    // over every job of the run
    let wall_s = wall_before + wall0.elapsed().as_secs_f64();
    let peak_rss = crate::bench::peak_rss_bytes();
    let loop_cpu = cpu0
        .zip(crate::bench::thread_cpu_and_wait())
        .map(|(b, a)| (a.0 - b.0, a.1 - b.1));
    drop(tx);
    let writer_result = writer
        .map(|w| w.join().map_err(|_| anyhow!("the output writer panicked"))?)
        .transpose();
    if let Err(e) = writer_result {
        // the outputs written so far are kept (each file is written atomically), and the
        // probe records up to here are written if they can be
        if let Some(dir) = &ctx.out {
            output::optional_output("the probe records", probes.write(dir));
        }
        return Err(e.context(format!(
            "{origin}: run failed at step {}, t = {t:e}: writing the snapshots failed",
            stepper.stats.steps
        )));
    }
    if writer_stopped {
        bail!(
            "{origin}: run failed at step {}: the output writer stopped",
            stepper.stats.steps
        );
    }
    if let Some(f) = failure {
        // keep what was written (and the probe records up to the failure); report the failure
        if let Some(dir) = &ctx.out {
            probes.write(dir)?;
        }
        return Err(f.context(format!("{origin}: run failed")));
    }
    if let Some(why) = interrupted {
        let dir = ctx.out.as_ref().map(|d| d.root().to_path_buf()).unwrap_or_default();
        if let Some(d) = &ctx.out {
            probes.write(d)?;
        }
        return Err(Checkpointed {
            why,
            step: stepper.stats.steps,
            time: t,
            checkpoint: checkpoint_path.unwrap_or_default(),
            dir,
        }
        .into());
    }

    let now = Totals {
        work: stepper.stats.wall_work,
        ..Totals::of(&parts, &stepper.walls)
    };
    let stats = &stepper.stats;
    let mut extra = serde_json::Map::new();
    extra.insert("rebuilds".into(), stats.rebuilds.into());
    extra.insert("pairs".into(), stats.pairs.into());
    extra.insert("cells".into(), 1.into());
    // where this run's steps went (seconds per phase, wall clock) and their pair work
    let prof = &stepper.profile;
    let phases: serde_json::Map<String, serde_json::Value> = csph_physics::stepper::StepProfile::PHASES
        .iter()
        .zip(prof.seconds)
        .map(|(k, s)| (k.to_string(), s.into()))
        .collect();
    extra.insert("phase_s".into(), phases.into());
    extra.insert("interactions".into(), prof.interactions.into());
    extra.insert("listed_pairs".into(), prof.listed.into());
    if let Some((cpu, wait)) = loop_cpu {
        // the stepping loop's thread only (the writer thread is not in it)
        extra.insert("loop_cpu_s".into(), cpu.into());
        extra.insert("loop_wait_s".into(), wait.into());
    }
    if let Some(b) = peak_rss {
        // the process's high-water mark up to the end of the stepping loop (set-up included,
        // the final outputs not)
        extra.insert("peak_rss_bytes".into(), b.into());
    }
    if stats.wall_work != 0.0 {
        // the pistons' work on the matter (the energy balance is E = E0 + W)
        extra.insert("wall_work".into(), stats.wall_work.into());
    }
    let end = RunEnd {
        dim: D,
        snapshot: snapshot_of(&parts, t, stats.steps),
        n_particles: parts.len(),
        steps: stats.steps,
        wall_s,
        time: t,
        drift: Drift::between(&start, &now),
        threads: 1,
        energy_floored: stats.energy_floored,
        extra,
    };
    finish(
        setup,
        ctx.out.as_ref(),
        end,
        |dir, _| {
            probes.record(&parts, t, true);
            probes.write(dir)
        },
        |_, _| {},
    )
}

/// The single-cell run's checkpoint before the step `(t, dt)`, `wall_s` into the run: the
/// runtime's format with one cell, and the stepper's state, from which the run continues
/// bitwise.
#[allow(clippy::too_many_arguments)]
fn serial_checkpoint<const D: usize, K: Kernel, S: PairScheme<D>>(
    parts: &Particles<D>,
    stepper: &Stepper<D, K, S>,
    schedule: &Schedule,
    (t, dt): (f64, f64),
    start: &Totals<D>,
    probes: &crate::probes::Probes,
    scene: u64,
    checkpoint_every: u64,
    wall_s: f64,
) -> Checkpoint<D> {
    let stats = stepper.stats;
    let n = parts.len().max(1) as f64;
    let centre = parts.x.iter().fold(Vector::<D>::zeros(), |a, x| a + x) / n;
    let mut state = CoordinatorState::new(vec![centre]);
    state.t = t;
    state.step = stats.steps;
    state.next_out = schedule.next_out();
    state.n_out = schedule.snapshots();
    state.start_totals = Some(*start);
    // the totals now, with the moving walls' work so far (a run continued on the runtime
    // counts its cells' work from there)
    state.last_totals = Some(Totals {
        energy_floored: stats.energy_floored,
        work: stats.wall_work,
        ..Totals::of(parts, &stepper.walls)
    });
    state.rebuilds = stats.rebuilds;
    state.wall_s = wall_s;
    (state.probe_rows, state.probe_next) = probes.state();
    state.next = Some(StepCommand::continuing(stats.steps + 1, dt, !probes.is_empty()));
    Checkpoint {
        version: csph_runtime::PROTOCOL_VERSION,
        scene,
        driver: CheckpointDriver::SingleCell,
        config: DecompositionConfig {
            cells: 1,
            threads: 1,
            checkpoint_every,
            ..Default::default()
        },
        state,
        cells: vec![ParticleBatch::of(parts)],
        lists: vec![None],
        rebuilds: vec![stats.rebuilds],
        stepper: Some(stepper.build_state()),
    }
}
