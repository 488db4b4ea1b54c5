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

use crate::driver::schedule::Schedule;
use crate::driver::{Prepared, RunEnd, Setup, dispatch_scene, finish, open_outputs, snapshot_of};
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
    let setup = Setup::new(loaded)?;
    let out = open_outputs(loaded, opts, true)?;
    dispatch_scene(
        &setup,
        Simulate {
            setup: &setup,
            opts,
            out,
        },
    )
}

/// The single-cell run of one model set.
struct Simulate<'a> {
    setup: &'a Setup<'a>,
    opts: &'a RunOptions,
    out: Option<OutputDir>,
}

impl<const D: usize> ModelVisitor<D> for Simulate<'_> {
    type Output = Result<RunOutcome>;
    fn visit<K: Kernel, S: PairScheme<D>>(self, kernel: K, scheme: S) -> Result<RunOutcome> {
        simulate::<D, K, S>(self, kernel, scheme)
    }
}

enum Job {
    Snapshot(Snapshot, usize),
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
    stepper
        .initialise(&mut parts)
        .map_err(|e| anyhow!("{origin}: initial state (cell 0): {e}"))?;
    let walls = stepper.walls.clone();
    let start = Totals::of(&parts, &walls);
    let mut probes = crate::probes::Probes::of(scene, D, parts.solid.is_some());
    probes.record(&parts, 0.0, true);

    // writer thread: snapshots are written off the compute path
    let (tx, rx) = mpsc::sync_channel::<Job>(2);
    let writer = ctx.out.clone().map(|dir| {
        let profiles = scene.output.profiles && D == 1;
        std::thread::spawn(move || -> Result<()> {
            let mut series = output::vtk::PvdSeries::new(dir.path("snapshots.pvd"));
            for job in rx {
                match job {
                    Job::Snapshot(snap, k) => {
                        let name = format!("snap_{k:05}.vtu");
                        output::vtk::write_vtu(dir.path(&name), &snap)?;
                        series.add(snap.time, &name)?;
                        if profiles {
                            output::csv::write_profile_csv(dir.path(format!("profile_{k:05}.csv")), &snap)?;
                        }
                    }
                }
            }
            Ok(())
        })
    });

    let t_end = scene.t_end;
    let mut schedule = Schedule::new(t_end, scene.output.snapshot_every);
    let mut t = 0.0;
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
    let mut failure = None;
    let mut writer_stopped = false;
    // the next step's size when it was taken from the predicted state (pipelined dt)
    let mut predicted: Option<(f64, usize)> = None;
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
        if !probes.is_empty() {
            probes.record(&parts, t, false);
        }
        if let Some(b) = &bar {
            let el = wall0.elapsed().as_secs_f64();
            b.set_position((1000.0 * t / t_end) as u64);
            b.set_message(format!(
                "step {} t={t:.4e} {:.3e} particle-steps/s",
                stepper.stats.steps,
                n * stepper.stats.steps as f64 / el.max(1e-9)
            ));
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let wall_s = wall0.elapsed().as_secs_f64();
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

    let now = Totals::of(&parts, &walls);
    let stats = &stepper.stats;
    let mut extra = serde_json::Map::new();
    extra.insert("rebuilds".into(), stats.rebuilds.into());
    extra.insert("pairs".into(), stats.pairs.into());
    extra.insert("cells".into(), 1.into());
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
