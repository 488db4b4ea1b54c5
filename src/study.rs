//! `csph bench overlap SCENE`: the communication/computation overlap study. Sweeps exchange
//! strategy × network model (presets, and the first one's latency and bandwidth scaled) ×
//! emulated rank count × cells per rank on one scene, each run on emulated ranks, and writes
//! `overlap.csv` (one row per run) with `overlap_speedup.png` and `overlap_hidden.png`:
//! the speed-up over one rank and the hidden-communication fraction against the halo/own
//! particle ratio, where masking stops hiding the communication.
//!
//! Speed-up is the emulator's predicted time per step of one rank (one cell) over that of
//! the run; `vs_blocking` is the blocking run's predicted time over this run's at the same
//! network, ranks and cells. The halo/own ratio is the emulator's (halo particles received /
//! own particles, mean of the first and last rebuild).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use csph_runtime::emulate::{Emulation, NetworkModel};
use csph_runtime::{DecompositionConfig, ExchangeStrategy, Mode};

use crate::output::csv::csv_text;
use crate::output::plot::{PlotSpec, Series, SeriesStyle, line_plot};
use crate::output::write_atomic;
use crate::parallel::{ParallelOptions, run_parallel_loaded};
use crate::run::RunOptions;
use crate::scene::load_scene;

/// Options of the overlap study.
#[derive(clap::Args, Debug, Clone)]
pub struct OverlapArgs {
    /// The scene.
    pub scene: PathBuf,
    /// Output folder (overlap.csv, the plots).
    #[arg(long, default_value = "bench/overlap")]
    pub out: PathBuf,
    /// Scene overrides, as for `run` (e.g. `t_end=...` to shorten the runs).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Emulated rank counts.
    #[arg(long, value_delimiter = ',', default_value = "16,64,256")]
    pub ranks: Vec<usize>,
    /// Cells per rank (particles per cell = particles / (ranks × this)).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub cells_per_rank: Vec<usize>,
    /// Network presets (the first is also scaled by --scales).
    #[arg(long, value_delimiter = ',', default_value = "ib-hdr,ethernet-10g")]
    pub networks: Vec<String>,
    /// Factors on the first network's latency (L) and, separately, on its bandwidth.
    #[arg(long, value_delimiter = ',', default_value = "0.1,10")]
    pub scales: Vec<f64>,
    /// Exchange strategies.
    #[arg(long, value_delimiter = ',', default_value = "inner_first,blocking,bulk_synchronous")]
    pub strategies: Vec<String>,
    /// Worker threads of each run.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Repetitions of every run: the table gives the median predicted time per step (the
    /// emulator charges measured CPU times, which carry the machine's noise) and the
    /// repetitions' spread.
    #[arg(long, default_value_t = 1)]
    pub reps: usize,
}

/// One run of the study.
struct Row {
    strategy: ExchangeStrategy,
    network: String,
    latency_scale: f64,
    bandwidth_scale: f64,
    ranks: usize,
    cells: usize,
    particles_per_cell: f64,
    halo_own: f64,
    time_per_step_s: f64,
    /// (max − min) / median of the repetitions' time per step.
    spread: f64,
    efficiency: f64,
    hidden_fraction: f64,
    exposed_wait_share: f64,
    inner_fraction: f64,
}

/// A network preset with its latency and bandwidth scaled.
fn network(name: &str, latency: f64, bandwidth: f64) -> Result<NetworkModel> {
    let mut m = NetworkModel::parse(name)?;
    m.latency_s *= latency;
    m.gap_per_byte_s /= bandwidth;
    if latency != 1.0 || bandwidth != 1.0 {
        m.name = format!("{name} L×{latency} bw×{bandwidth}");
    }
    Ok(m)
}

/// Runs the study and writes its table and plots.
pub fn run(args: &OverlapArgs) -> Result<()> {
    let strategies: Vec<ExchangeStrategy> = args
        .strategies
        .iter()
        .map(|s| s.parse().map_err(|e: String| anyhow::anyhow!("--strategies: {e}")))
        .collect::<Result<_>>()?;
    if args.ranks.is_empty() || args.ranks.contains(&0) || args.cells_per_rank.contains(&0) {
        bail!("--ranks and --cells-per-rank must be positive");
    }
    let Some(first) = args.networks.first() else {
        bail!("--networks: at least one network");
    };
    let loaded = load_scene(&args.scene, &args.set)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
    let mut nets: Vec<(String, f64, f64)> = args.networks.iter().map(|n| (n.clone(), 1.0, 1.0)).collect();
    for &s in &args.scales {
        nets.push((first.clone(), s, 1.0));
        nets.push((first.clone(), 1.0, s));
    }
    let emulated = |net: &NetworkModel, ranks: usize, cells: usize, ex: ExchangeStrategy| {
        let opts = ParallelOptions {
            run: RunOptions {
                no_output: true,
                ..Default::default()
            },
            decomposition: DecompositionConfig {
                cells,
                threads: args.threads,
                mode: Mode::Static,
                exchange: ex,
                trace_steps: 0,
                ..Default::default()
            },
            halo_delay: None,
            emulate: Some(Emulation {
                ranks,
                network: net.clone(),
            }),
        };
        run_parallel_loaded(&loaded, &opts)
    };
    // one rank, one cell: the speed-up's reference
    let mut ones = Vec::new();
    let mut particles = 0.0;
    for _ in 0..args.reps.max(1) {
        let one = emulated(&network(first, 1.0, 1.0)?, 1, 1, ExchangeStrategy::InnerFirst)?;
        ones.push(one.emulation.as_ref().map(|e| e.time_per_step(0)).unwrap_or(0.0));
        particles = one.outcome.summary.n_particles as f64;
    }
    ones.sort_by(f64::total_cmp);
    let t1 = ones[ones.len() / 2];
    let mut rows = Vec::new();
    for (name, ls, bs) in &nets {
        let net = network(name, *ls, *bs)?;
        for &ranks in &args.ranks {
            for &cpr in &args.cells_per_rank {
                let cells = ranks * cpr;
                if cells as f64 > particles {
                    continue;
                }
                for &ex in &strategies {
                    let mut reps = Vec::with_capacity(args.reps.max(1));
                    for _ in 0..args.reps.max(1) {
                        let o = emulated(&net, ranks, cells, ex)
                            .with_context(|| format!("{} on {ranks} ranks, {cells} cells, {}", net.name, ex.name()))?;
                        let t = o.emulation.as_ref().map(|e| e.time_per_step(0)).unwrap_or(0.0);
                        reps.push((t, o));
                    }
                    reps.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let (lo, hi) = (reps[0].0, reps[reps.len() - 1].0);
                    let (_, o) = reps.swap_remove(reps.len() / 2);
                    let Some(em) = o.emulation.as_ref() else {
                        bail!("an emulated run without its report");
                    };
                    let ov = &o.outcome.summary.extra["overlap"];
                    let f = |k: &str| ov[k].as_f64().unwrap_or(0.0);
                    let t = em.time_per_step(0);
                    let steps = em.steps.iter().filter(|s| s.step > 0).count().max(1) as f64;
                    let row = Row {
                        strategy: ex,
                        network: name.clone(),
                        latency_scale: *ls,
                        bandwidth_scale: *bs,
                        ranks,
                        cells,
                        particles_per_cell: particles / cells as f64,
                        halo_own: 0.5 * (em.halo_fraction_start + em.halo_fraction_end),
                        time_per_step_s: t,
                        spread: (hi - lo) / t.max(1e-300),
                        efficiency: em.efficiency(0..usize::MAX),
                        hidden_fraction: f("hidden_fraction"),
                        exposed_wait_share: f("exposed_wait_s") / (cells as f64 * t * steps).max(1e-300),
                        inner_fraction: f("inner_fraction"),
                    };
                    eprintln!(
                        "overlap: {:<16} {:<28} ranks {ranks:>5} cells {cells:>5}: {:.3e} s/step, hidden {:.3}, halo/own {:.3}",
                        ex.name(),
                        net.name,
                        t,
                        row.hidden_fraction,
                        row.halo_own
                    );
                    rows.push(row);
                }
            }
        }
    }
    write_table(&args.out, &rows, t1)?;
    plots(&args.out, &rows, t1, first);
    println!(
        "overlap study: {} runs ({} particles) in {}",
        rows.len(),
        particles,
        args.out.display()
    );
    Ok(())
}

/// `overlap.csv`.
fn write_table(dir: &Path, rows: &[Row], t1: f64) -> Result<()> {
    let key = |r: &Row| {
        (
            r.network.clone(),
            r.latency_scale.to_bits(),
            r.bandwidth_scale.to_bits(),
            r.ranks,
            r.cells,
        )
    };
    let blocking: HashMap<_, f64> = rows
        .iter()
        .filter(|r| r.strategy == ExchangeStrategy::Blocking)
        .map(|r| (key(r), r.time_per_step_s))
        .collect();
    let header = [
        "strategy",
        "network",
        "latency_scale",
        "bandwidth_scale",
        "ranks",
        "cells",
        "particles_per_cell",
        "halo_own",
        "time_per_step_s",
        "spread",
        "speedup",
        "efficiency",
        "vs_blocking",
        "hidden_fraction",
        "exposed_wait_share",
        "inner_fraction",
    ]
    .map(String::from)
    .to_vec();
    let records = rows.iter().map(|r| {
        let vs = blocking
            .get(&key(r))
            .map(|b| format!("{:.4}", b / r.time_per_step_s.max(1e-300)))
            .unwrap_or_default();
        vec![
            r.strategy.name().to_string(),
            r.network.clone(),
            r.latency_scale.to_string(),
            r.bandwidth_scale.to_string(),
            r.ranks.to_string(),
            r.cells.to_string(),
            format!("{:.1}", r.particles_per_cell),
            format!("{:.4}", r.halo_own),
            format!("{:.4e}", r.time_per_step_s),
            format!("{:.3}", r.spread),
            format!("{:.3}", t1 / r.time_per_step_s.max(1e-300)),
            format!("{:.4}", r.efficiency),
            vs,
            format!("{:.4}", r.hidden_fraction),
            format!("{:.4}", r.exposed_wait_share),
            format!("{:.4}", r.inner_fraction),
        ]
    });
    write_atomic(
        dir.join("overlap.csv"),
        csv_text(std::iter::once(header).chain(records)).as_bytes(),
    )?;
    Ok(())
}

/// The plots: speed-up (first network, unscaled, per strategy) and hidden fraction
/// (inner-first, per network) against the halo/own ratio.
fn plots(dir: &Path, rows: &[Row], t1: f64, first: &str) {
    let mut speed = Vec::new();
    for ex in [
        ExchangeStrategy::InnerFirst,
        ExchangeStrategy::Blocking,
        ExchangeStrategy::BulkSynchronous,
    ] {
        let mut pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.strategy == ex && r.network == first && r.latency_scale == 1.0 && r.bandwidth_scale == 1.0)
            .map(|r| (r.halo_own.max(1e-6), t1 / r.time_per_step_s.max(1e-300)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !pts.is_empty() {
            speed.push(Series {
                name: ex.name().into(),
                points: pts,
                style: SeriesStyle::LinePoints,
            });
        }
    }
    let mut hidden: HashMap<String, Vec<(f64, f64)>> = HashMap::new();
    for r in rows.iter().filter(|r| r.strategy == ExchangeStrategy::InnerFirst) {
        let name = match (r.latency_scale, r.bandwidth_scale) {
            (l, b) if l == 1.0 && b == 1.0 => r.network.clone(),
            (l, b) => format!("{} L×{l} bw×{b}", r.network),
        };
        hidden
            .entry(name)
            .or_default()
            .push((r.halo_own.max(1e-6), r.hidden_fraction));
    }
    let mut hidden: Vec<Series> = hidden
        .into_iter()
        .map(|(name, mut points)| {
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            Series {
                name,
                points,
                style: SeriesStyle::LinePoints,
            }
        })
        .collect();
    hidden.sort_by(|a, b| a.name.cmp(&b.name));
    for (file, title, y, series) in [
        (
            "overlap_speedup.png",
            format!("Speed-up over one rank ({first})"),
            "speed-up",
            speed,
        ),
        (
            "overlap_hidden.png",
            "Hidden communication, inner-first".to_string(),
            "hidden fraction",
            hidden,
        ),
    ] {
        crate::output::optional_output(
            file,
            line_plot(
                dir.join(file),
                &PlotSpec {
                    title,
                    x_label: "halo / own particles".into(),
                    y_label: y.into(),
                    log_x: true,
                    series,
                    ..Default::default()
                },
            ),
        );
    }
}
