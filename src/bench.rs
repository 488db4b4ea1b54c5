//! Whole-run benchmarks: accuracy against exact solutions and single-core speed.
//!
//! * `precision` runs Sod (1D), Sedov–Taylor 2D and Noh 2D at several lattice spacings with
//!   each method (classic SPH; CSPH order 1 and 2 with the acoustic solver; CSPH order 2 with
//!   HLLC; CSPH order 2 without the kernel-gradient correction). It writes `precision.csv`,
//!   the observed convergence order between successive resolutions,
//!   `order_p = ln(E_coarse/E_fine) / ln(h_coarse/h_fine)` with `h ∝ N^(−1/d)`, a least-squares
//!   slope of `ln E` against `ln h` over all levels, and per scene a work–precision diagram
//!   (`work_precision_SCENE.png`: L1(ρ) against wall time) and a convergence diagram
//!   (`convergence_SCENE.png`: L1(ρ) against N).
//! * `throughput` measures particle-steps per second of the stepping loop (one core, the
//!   single-cell driver) on a 3D Sedov blast (≈ 60 neighbours inside the kernel support) and a
//!   2D Gresho vortex, each at ≥ 100k particles, for several repetitions, and reports the
//!   median with the spread.
//!
//! Runs go through [`run_loaded`] in-process with `no_output`, so no particle files are
//! written. A run that fails (e.g. a negative density) is a result, not an abort: it is
//! recorded in the tables with its message.
//!
//! Wall times are those of the stepping loop ([`crate::output::summary::Summary::wall_s`]):
//! scene loading, particle set-up and the initial state are not counted.

use crate::driver::{RunOptions, count_particles, method_choice};
use crate::output::csv::csv_text;
use crate::output::plot::{PlotSpec, Series, SeriesStyle, line_plot};
use crate::output::{OutputDir, write_atomic};
use crate::run::run_loaded;
use crate::scene::load_scene;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `csph bench`: the benchmark to run and its options.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Which benchmark.
    #[command(subcommand)]
    pub mode: BenchMode,
}

/// The benchmarks.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum BenchMode {
    /// Accuracy: L1 errors and convergence orders on Sod, Sedov 2D and Noh 2D per method,
    /// `precision.csv`, work-precision and convergence PNGs.
    Precision(CommonArgs),
    /// Speed: particle-steps per second on one core (3D Sedov and 2D Gresho, ≥ 100k
    /// particles), median over repetitions, `throughput.csv`.
    Throughput(ThroughputArgs),
    /// Communication/computation overlap: exchange strategy × network × emulated ranks ×
    /// cells per rank on a scene, `overlap.csv` and plots against the halo/own ratio.
    Overlap(crate::study::OverlapArgs),
}

/// Options every benchmark takes.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Folder for the CSV, Markdown and PNG results (created).
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// A much smaller sweep for smoke-testing (well under a minute).
    #[arg(long)]
    pub quick: bool,
    /// Folder holding the scene files (`sod.toml`, `sedov2d.toml`, ...).
    #[arg(long, default_value = "inputs")]
    pub inputs: PathBuf,
}

/// Options of the throughput benchmark.
#[derive(clap::Args, Debug, Clone)]
pub struct ThroughputArgs {
    /// Output folder, quick mode, scene folder.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Repetitions of every run (default 5, 1 with `--quick`); the median is reported.
    #[arg(long)]
    pub reps: Option<usize>,
}

/// Runs the benchmark `args` names; results go to its `--out` folder and stdout.
pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.mode {
        BenchMode::Overlap(o) => crate::study::run(o),
        BenchMode::Precision(common) => {
            let rows = precision(common)?;
            let failures = rows.iter().filter(|r| r.failure.is_some()).count();
            if failures > 0 {
                eprintln!(
                    "precision: {failures} of {} runs failed (recorded in the tables)",
                    rows.len()
                );
            }
            Ok(())
        }
        BenchMode::Throughput(t) => {
            throughput(&t.common, t.reps)?;
            Ok(())
        }
    }
}

/// A numerical method as a list of scene overrides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MethodSpec {
    /// Label used in tables, plots and the CSV.
    pub label: &'static str,
    /// Reconstruction order (CSPH); `None` for classic SPH.
    pub order: Option<u8>,
    /// `method.*` overrides that select it.
    pub overrides: &'static [&'static str],
}

/// Classic SPH (Monaghan viscosity, scene defaults α = 1, β = 2).
pub const SPH: MethodSpec = MethodSpec {
    label: "sph",
    order: None,
    overrides: &["method.scheme=sph"],
};
/// CSPH, first order, acoustic pair solver.
pub const CSPH_O1: MethodSpec = MethodSpec {
    label: "csph-acoustic-o1",
    order: Some(1),
    overrides: &["method.scheme=csph", "method.riemann=acoustic", "method.order=1"],
};
/// CSPH, second order (limited reconstruction), acoustic pair solver.
pub const CSPH_O2: MethodSpec = MethodSpec {
    label: "csph-acoustic-o2",
    order: Some(2),
    overrides: &["method.scheme=csph", "method.riemann=acoustic", "method.order=2"],
};
/// CSPH, second order, HLLC pair solver.
pub const CSPH_HLLC_O2: MethodSpec = MethodSpec {
    label: "csph-hllc-o2",
    order: Some(2),
    overrides: &["method.scheme=csph", "method.riemann=hllc", "method.order=2"],
};
/// CSPH, second order, acoustic, without the kernel-gradient correction.
pub const CSPH_O2_UNCORRECTED: MethodSpec = MethodSpec {
    label: "csph-acoustic-o2-uncorrected",
    order: Some(2),
    overrides: &[
        "method.scheme=csph",
        "method.riemann=acoustic",
        "method.order=2",
        "method.correction=false",
    ],
};

/// CSPH, second order, acoustic, with the continuity-equation density instead of the
/// default kernel sum (what the kernel sum changes, in error and in time).
pub const CSPH_O2_CONTINUITY: MethodSpec = MethodSpec {
    label: "csph-acoustic-o2-continuity",
    order: Some(2),
    overrides: &[
        "method.scheme=csph",
        "method.riemann=acoustic",
        "method.order=2",
        "method.density=continuity",
    ],
};

/// The methods the precision sweep compares.
pub const PRECISION_METHODS: [MethodSpec; 6] = [
    SPH,
    CSPH_O1,
    CSPH_O2,
    CSPH_HLLC_O2,
    CSPH_O2_UNCORRECTED,
    CSPH_O2_CONTINUITY,
];
/// The methods the throughput benchmark times.
pub const THROUGHPUT_METHODS: [MethodSpec; 4] = [SPH, CSPH_O1, CSPH_O2, CSPH_HLLC_O2];

/// One scene of the precision sweep.
#[derive(Clone, Debug)]
pub struct SweepScene {
    /// Short name (file names, CSV).
    pub name: &'static str,
    /// Title for tables and plots.
    pub title: &'static str,
    /// Scene file name inside the inputs folder.
    pub file: &'static str,
    /// Spatial dimension (for `h ∝ N^(−1/d)`).
    pub dim: usize,
    /// Lattice spacings, coarse to fine.
    pub spacings: Vec<f64>,
    /// When set, `energy_injections[0].radius` is overridden to this many spacings, so the
    /// blast is deposited over the same number of particles at every resolution (the scene
    /// files use 2.5 spacings, about the kernel support).
    pub injection_spacings: Option<f64>,
}

/// The scenes and spacings of the precision sweep (`quick`: three coarse levels each).
pub fn precision_scenes(quick: bool) -> Vec<SweepScene> {
    let r2 = std::f64::consts::SQRT_2;
    let sod = if quick {
        vec![0.005, 0.0025, 0.00125]
    } else {
        vec![0.005, 0.0025, 0.00125, 0.000625, 0.0003125]
    };
    // 2D levels about a factor √2 apart in spacing, i.e. a factor 2 in particle number.
    // Sedov's box lattice has round(1 / spacing) sites per axis; an even count keeps the blast
    // centre between sites at every level (an odd count puts a particle on the centre, which
    // changes the discrete problem and makes the errors jump between odd and even levels).
    let per_axis = |counts: &[f64]| counts.iter().map(|n| 1.0 / n).collect::<Vec<_>>();
    let sedov = if quick {
        per_axis(&[24.0, 34.0, 48.0])
    } else {
        per_axis(&[50.0, 70.0, 100.0, 140.0])
    };
    // Noh's disc lattice is always even per axis (see `scene::setup`)
    let levels = |coarse: f64, k: usize| (0..k).map(|i| coarse / r2.powi(i as i32)).collect::<Vec<_>>();
    let noh = if quick { levels(0.08, 3) } else { levels(0.04, 4) };
    vec![
        SweepScene {
            name: "sod",
            title: "Sod shock tube (1D)",
            file: "sod.toml",
            dim: 1,
            spacings: sod,
            injection_spacings: None,
        },
        SweepScene {
            name: "sedov2d",
            title: "Sedov-Taylor blast (2D)",
            file: "sedov2d.toml",
            dim: 2,
            spacings: sedov,
            injection_spacings: Some(2.5),
        },
        SweepScene {
            name: "noh2d",
            title: "Noh implosion (2D)",
            file: "noh2d.toml",
            dim: 2,
            spacings: noh,
            injection_spacings: None,
        },
    ]
}

/// One run of the precision sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct PrecisionRow {
    /// Scene short name.
    pub scene: String,
    /// Method label.
    pub method: String,
    /// Reconstruction order (CSPH), `None` for SPH.
    pub order: Option<u8>,
    /// Spatial dimension.
    pub dim: usize,
    /// Lattice spacing.
    pub spacing: f64,
    /// Particles.
    pub n: usize,
    /// Steps taken (`None` when the run failed).
    pub steps: Option<u64>,
    /// Wall time of the stepping loop, seconds.
    pub wall_s: Option<f64>,
    /// L1 errors of density, velocity and pressure against the exact solution.
    pub l1: Option<[f64; 3]>,
    /// Observed order against the next coarser successful level of the same method (ρ, v, p).
    pub observed_order: Option<[f64; 3]>,
    /// On-CPU time of the whole run (set-up included), seconds; Linux only.
    pub cpu_s: Option<f64>,
    /// Time the run was runnable but waited for a CPU (other load on the machine), seconds.
    pub wait_s: Option<f64>,
    /// Relative energy drift of the run.
    pub energy_drift: Option<f64>,
    /// The error message of a failed run.
    pub failure: Option<String>,
}

/// Observed convergence order between a coarse run (`e_coarse` with `n_coarse` particles) and
/// a fine one in `dim` dimensions: `ln(E_c/E_f) / ln(h_c/h_f)` with `h ∝ N^(−1/d)`.
/// Positive when the error falls as the resolution rises.
pub fn observed_order(e_coarse: f64, e_fine: f64, n_coarse: usize, n_fine: usize, dim: usize) -> f64 {
    let log_h_ratio = (n_fine as f64 / n_coarse as f64).ln() / dim as f64;
    (e_coarse / e_fine).ln() / log_h_ratio
}

/// Least-squares slope of `ln E` against `ln h` (`h ∝ N^(−1/d)`) over `(N, E)` points: the
/// fitted convergence order. `None` with fewer than two points or a non-positive error.
pub fn fitted_order(points: &[(usize, f64)], dim: usize) -> Option<f64> {
    if points.len() < 2 || points.iter().any(|&(n, e)| n == 0 || !e.is_finite() || e <= 0.0) {
        return None;
    }
    let xs: Vec<f64> = points.iter().map(|&(n, _)| -(n as f64).ln() / dim as f64).collect();
    let ys: Vec<f64> = points.iter().map(|&(_, e)| e.ln()).collect();
    let k = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / k, ys.iter().sum::<f64>() / k);
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Median of the finite values (`NaN` when there are none).
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

/// On-CPU time and run-queue wait of the calling thread so far, seconds, from Linux's
/// `/proc/thread-self/schedstat` (nanoseconds on a CPU, nanoseconds runnable but waiting
/// for one). `None` where the file does not exist (not Linux, or no schedstats).
pub fn thread_cpu_and_wait() -> Option<(f64, f64)> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let mut fields = text.split_whitespace().map(|f| f.parse::<f64>());
    let on_cpu = fields.next()?.ok()?;
    let waiting = fields.next()?.ok()?;
    Some((on_cpu * 1e-9, waiting * 1e-9))
}

/// The process's peak resident set so far (`VmHWM` of `/proc/self/status`), bytes; `None`
/// where the file does not exist (not Linux).
pub fn peak_rss_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Runs `f`; returns its result with the on-CPU time and the run-queue wait it took.
fn with_cpu_time<T>(f: impl FnOnce() -> T) -> (T, Option<(f64, f64)>) {
    let before = thread_cpu_and_wait();
    let out = f();
    let after = thread_cpu_and_wait();
    (out, before.zip(after).map(|(b, a)| (a.0 - b.0, a.1 - b.1)))
}

/// The message of an error with its causes, on one line.
fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace(['\n', '\r'], " ")
}

/// Runs the precision sweep; writes `precision.csv`, `precision.md` and the PNGs into
/// `args.out`, prints the Markdown tables, and returns the rows.
pub fn precision(args: &CommonArgs) -> Result<Vec<PrecisionRow>> {
    let dir = OutputDir::create(&args.out)?;
    let scenes = precision_scenes(args.quick);
    let total: usize = scenes.iter().map(|s| s.spacings.len() * PRECISION_METHODS.len()).sum();
    let mut rows = Vec::with_capacity(total);
    let mut k = 0;
    for sc in &scenes {
        let path = args.inputs.join(sc.file);
        for &spacing in &sc.spacings {
            for method in &PRECISION_METHODS {
                k += 1;
                let mut overrides: Vec<String> = method.overrides.iter().map(|s| s.to_string()).collect();
                overrides.push(format!("lattice.spacing={spacing}"));
                if let Some(f) = sc.injection_spacings {
                    overrides.push(format!("energy_injections[0].radius={}", f * spacing));
                }
                let row = precision_run(sc, method, spacing, &path, &overrides)?;
                eprintln!(
                    "[{k}/{total}] {} {} n={} {}",
                    sc.name,
                    method.label,
                    row.n,
                    match (&row.failure, row.wall_s, row.l1) {
                        (Some(f), _, _) => format!("FAILED: {f}"),
                        (None, Some(w), Some(l1)) => format!("{w:.2} s, L1(rho) = {:.3e}", l1[0]),
                        _ => String::new(),
                    }
                );
                rows.push(row);
            }
        }
    }
    fill_observed_orders(&mut rows);
    write_atomic(dir.path("precision.csv"), precision_csv(&rows).as_bytes())?;
    let md = precision_markdown(&scenes, &rows);
    write_atomic(dir.path("precision.md"), md.as_bytes())?;
    for sc in &scenes {
        plot_scene(&dir, sc, &rows)?;
    }
    print!("{md}");
    Ok(rows)
}

fn precision_run(
    sc: &SweepScene,
    method: &MethodSpec,
    spacing: f64,
    path: &Path,
    overrides: &[String],
) -> Result<PrecisionRow> {
    // a scene that does not load is a mistake in this benchmark, not a result: stop
    let loaded =
        load_scene(path, overrides).with_context(|| format!("loading {} for {}", path.display(), method.label))?;
    let mut label = method_choice(&loaded.scene).label();
    if loaded.scene.method.density == csph_physics::density::DensityUpdate::Continuity {
        label.push_str("-continuity");
    }
    if label != method.label {
        eprintln!("note: {} runs as '{label}'", method.label);
    }
    let mut row = PrecisionRow {
        scene: sc.name.to_string(),
        method: method.label.to_string(),
        order: method.order,
        dim: sc.dim,
        spacing,
        n: 0,
        steps: None,
        wall_s: None,
        l1: None,
        observed_order: None,
        cpu_s: None,
        wait_s: None,
        energy_drift: None,
        failure: None,
    };
    let opts = RunOptions {
        no_output: true,
        progress: false,
        ..RunOptions::default()
    };
    let (result, cpu) = with_cpu_time(|| run_loaded(&loaded, &opts));
    row.cpu_s = cpu.map(|c| c.0);
    row.wait_s = cpu.map(|c| c.1);
    match result {
        Ok(outcome) => {
            let s = &outcome.summary;
            row.n = s.n_particles;
            row.steps = Some(s.steps);
            row.wall_s = Some(s.wall_s);
            row.energy_drift = Some(s.energy_drift);
            match &outcome.validation {
                Some(v) => row.l1 = Some([v.l1_rho, v.l1_v, v.l1_p]),
                None => row.failure = Some("the scene declares no exact solution".into()),
            }
        }
        Err(e) => {
            row.n = count_particles(&loaded).unwrap_or(0);
            row.failure = Some(one_line(&e));
        }
    }
    Ok(row)
}

/// Successful rows of one scene and method, coarse to fine.
fn series_of<'a>(rows: &'a [PrecisionRow], scene: &str, method: &str) -> Vec<&'a PrecisionRow> {
    let mut v: Vec<&PrecisionRow> = rows
        .iter()
        .filter(|r| r.scene == scene && r.method == method && r.failure.is_none() && r.l1.is_some())
        .collect();
    v.sort_by_key(|r| r.n);
    v
}

fn fill_observed_orders(rows: &mut [PrecisionRow]) {
    for i in 0..rows.len() {
        if rows[i].failure.is_some() {
            continue;
        }
        let Some(fine) = rows[i].l1 else { continue };
        // the next coarser successful level of the same scene and method
        let coarser = rows
            .iter()
            .filter(|r| {
                r.scene == rows[i].scene && r.method == rows[i].method && r.n < rows[i].n && r.failure.is_none()
            })
            .max_by_key(|r| r.n)
            .and_then(|r| r.l1.map(|l| (r.n, l)));
        if let Some((n_c, coarse)) = coarser {
            let (n_f, d) = (rows[i].n, rows[i].dim);
            rows[i].observed_order = Some(std::array::from_fn(|q| observed_order(coarse[q], fine[q], n_c, n_f, d)));
        }
    }
}

fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map(f).unwrap_or_default()
}

fn precision_csv(rows: &[PrecisionRow]) -> String {
    let header = [
        "scene",
        "method",
        "order",
        "n",
        "steps",
        "wall_s",
        "l1_rho",
        "l1_v",
        "l1_p",
        "spacing",
        "dim",
        "order_rho",
        "order_v",
        "order_p",
        "cpu_s",
        "wait_s",
        "energy_drift",
        "status",
        "message",
    ]
    .map(String::from);
    let records = rows.iter().map(|r| {
        let l1 = |q: usize| opt(r.l1, |l| format!("{:.6e}", l[q]));
        let oo = |q: usize| opt(r.observed_order, |o| format!("{:.4}", o[q]));
        [
            r.scene.clone(),
            r.method.clone(),
            opt(r.order, |o| o.to_string()),
            r.n.to_string(),
            opt(r.steps, |v| v.to_string()),
            opt(r.wall_s, |w| format!("{w:.4}")),
            l1(0),
            l1(1),
            l1(2),
            r.spacing.to_string(),
            r.dim.to_string(),
            oo(0),
            oo(1),
            oo(2),
            opt(r.cpu_s, |c| format!("{c:.4}")),
            opt(r.wait_s, |c| format!("{c:.4}")),
            opt(r.energy_drift, |e| format!("{e:.3e}")),
            if r.failure.is_some() { "failed" } else { "ok" }.to_string(),
            r.failure.clone().unwrap_or_default(),
        ]
    });
    csv_text(std::iter::once(header).chain(records))
}

fn fmt_order(o: f64) -> String {
    if o.is_finite() { format!("{o:.2}") } else { "–".into() }
}

fn precision_markdown(scenes: &[SweepScene], rows: &[PrecisionRow]) -> String {
    let mut s = String::new();
    for sc in scenes {
        let _ = writeln!(s, "### {}\n", sc.title);
        s.push_str(
            "| method | N | steps | wall s | on-CPU s | L1(ρ) | L1(v) | L1(p) | order ρ | order v | order p |\n",
        );
        s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        for m in &PRECISION_METHODS {
            let mut mine: Vec<&PrecisionRow> = rows
                .iter()
                .filter(|r| r.scene == sc.name && r.method == m.label)
                .collect();
            mine.sort_by_key(|r| r.n);
            for r in mine {
                match (&r.failure, r.l1) {
                    (None, Some(l1)) => {
                        let oo = |q: usize| opt(r.observed_order, |o| fmt_order(o[q]));
                        let _ = writeln!(
                            s,
                            "| {} | {} | {} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {} | {} | {} |",
                            r.method,
                            r.n,
                            opt(r.steps, |v| v.to_string()),
                            opt(r.wall_s, |w| format!("{w:.3}")),
                            opt(r.cpu_s, |c| format!("{c:.3}")),
                            l1[0],
                            l1[1],
                            l1[2],
                            oo(0),
                            oo(1),
                            oo(2)
                        );
                    }
                    _ => {
                        let msg = r.failure.as_deref().unwrap_or("no result").replace('|', "/");
                        let _ = writeln!(
                            s,
                            "| {} | {} | – | – | – | **failed**: {msg} | | | | | |",
                            r.method, r.n
                        );
                    }
                }
            }
        }
        s.push('\n');
    }
    s.push_str("### Fitted convergence order (least-squares slope of ln L1 against ln h, all successful levels)\n\n");
    s.push_str("| scene | method | levels | order ρ | order v | order p | finest-pair order ρ |\n");
    s.push_str("|---|---|---:|---:|---:|---:|---:|\n");
    for sc in scenes {
        for m in &PRECISION_METHODS {
            let label = m.label;
            let ser = series_of(rows, sc.name, label);
            let levels = ser.len();
            let tried = rows.iter().filter(|r| r.scene == sc.name && r.method == label).count();
            let fit = |q: usize| {
                let pts: Vec<(usize, f64)> = ser.iter().filter_map(|r| r.l1.map(|l| (r.n, l[q]))).collect();
                fitted_order(&pts, sc.dim).map(fmt_order).unwrap_or_else(|| "–".into())
            };
            let finest = ser
                .last()
                .and_then(|r| r.observed_order)
                .map(|o| fmt_order(o[0]))
                .unwrap_or_else(|| "–".into());
            let _ = writeln!(
                s,
                "| {} | {} | {levels}/{tried} | {} | {} | {} | {finest} |",
                sc.name,
                label,
                fit(0),
                fit(1),
                fit(2)
            );
        }
    }
    s.push('\n');
    s
}

fn plot_scene(dir: &OutputDir, sc: &SweepScene, rows: &[PrecisionRow]) -> Result<()> {
    let mut work = Vec::new();
    let mut conv = Vec::new();
    let use_cpu = rows.iter().filter(|r| r.failure.is_none()).all(|r| r.cpu_s.is_some());
    for m in &PRECISION_METHODS {
        let label = m.label;
        let ser = series_of(rows, sc.name, label);
        let pts = |x: &dyn Fn(&PrecisionRow) -> f64| -> Vec<(f64, f64)> {
            ser.iter()
                .filter_map(|r| r.l1.map(|l| (x(r), l[0])))
                .filter(|&(x, y)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite())
                .collect()
        };
        // on-CPU time where the OS gives it: on a shared machine the wall time also counts the
        // time spent waiting for a CPU, which is load, not work
        let wp = pts(&|r| if use_cpu { r.cpu_s } else { r.wall_s }.unwrap_or(f64::NAN));
        let cv = pts(&|r| r.n as f64);
        // every method keeps its series (and so its colour) in every plot; failures are named
        let tried = rows.iter().filter(|r| r.scene == sc.name && r.method == label).count();
        let failed = tried - ser.len();
        let name = match failed {
            0 => label.to_string(),
            f if f == tried => format!("{label} (all runs failed)"),
            f => format!("{label} ({f} of {tried} runs failed)"),
        };
        work.push(Series {
            name: name.clone(),
            points: wp,
            style: SeriesStyle::LinePoints,
        });
        conv.push(Series {
            name,
            points: cv,
            style: SeriesStyle::LinePoints,
        });
    }
    if work.iter().all(|s| s.points.is_empty()) {
        eprintln!("{}: no successful run, no plots", sc.name);
        return Ok(());
    }
    // reference slopes through the coarsest point of the first series: E ∝ h and E ∝ h²
    if let Some(&(n0, e0)) = conv.iter().find_map(|s| s.points.first()) {
        let n_max = conv
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .fold(n0, f64::max);
        for (order, name) in [(1.0, "reference: order 1"), (2.0, "reference: order 2")] {
            let at = |n: f64| e0 * (n / n0).powf(-order / sc.dim as f64);
            conv.push(Series {
                name: name.into(),
                points: vec![(n0, at(n0)), (n_max, at(n_max))],
                style: SeriesStyle::Line,
            });
        }
    }
    line_plot(
        dir.path(format!("work_precision_{}.png", sc.name)),
        &PlotSpec {
            title: format!("{}: work-precision", sc.title),
            x_label: if use_cpu {
                "on-CPU time of the run, s (one core)".into()
            } else {
                "wall time of the stepping loop, s (one core)".into()
            },
            y_label: "L1 error of density".into(),
            log_x: true,
            log_y: true,
            series: work,
        },
    )?;
    line_plot(
        dir.path(format!("convergence_{}.png", sc.name)),
        &PlotSpec {
            title: format!("{}: convergence", sc.title),
            x_label: "particles N".into(),
            y_label: "L1 error of density".into(),
            log_x: true,
            log_y: true,
            series: conv,
        },
    )?;
    Ok(())
}

/// One throughput case: a scene with overrides that make it ≥ 100k particles and a few
/// seconds long.
#[derive(Clone, Debug)]
pub struct ThroughputCase {
    /// Short name.
    pub name: &'static str,
    /// Scene file name inside the inputs folder.
    pub file: &'static str,
    /// Spatial dimension.
    pub dim: usize,
    /// Overrides (spacing, a shortened `t_end`, ...).
    pub overrides: Vec<String>,
}

/// The throughput cases (`quick`: ~10k particles each).
pub fn throughput_cases(quick: bool) -> Vec<ThroughputCase> {
    let ovr = |v: &[String]| v.to_vec();
    let (s3, t3) = if quick { (0.05, 0.004) } else { (0.02, 0.0015) };
    let (s2, t2) = if quick { (0.01, 0.01) } else { (0.003, 0.012) };
    vec![
        ThroughputCase {
            name: "sedov3d",
            file: "sedov3d.toml",
            dim: 3,
            overrides: ovr(&[
                format!("lattice.spacing={s3}"),
                format!("energy_injections[0].radius={}", 2.5 * s3),
                format!("t_end={t3}"),
            ]),
        },
        ThroughputCase {
            name: "gresho2d",
            file: "gresho.toml",
            dim: 2,
            overrides: ovr(&[format!("lattice.spacing={s2}"), format!("t_end={t2}")]),
        },
    ]
}

/// One timed run of the throughput benchmark.
#[derive(Clone, Debug, PartialEq)]
pub struct ThroughputRow {
    /// Case name.
    pub case: String,
    /// Method label.
    pub method: String,
    /// Repetition, from 0.
    pub rep: usize,
    /// Particles.
    pub n: usize,
    /// Steps.
    pub steps: u64,
    /// Wall time of the stepping loop, seconds.
    pub wall_s: f64,
    /// `n · steps / wall_s`.
    pub particle_steps_per_s: f64,
    /// Neighbours per particle in the pair list, `2 · pairs / n` (own pairs within
    /// `(support + skin) · h`; periodic images are not counted).
    pub list_neighbours: f64,
    /// Pair-list rebuilds during the run.
    pub rebuilds: u64,
    /// On-CPU time of the whole run (set-up included), seconds; Linux only.
    pub cpu_s: Option<f64>,
    /// Time the run was runnable but waited for a CPU (other load on the machine), seconds.
    pub wait_s: Option<f64>,
    /// The error message of a failed run.
    pub failure: Option<String>,
}

/// Runs the throughput benchmark; writes `throughput.csv` and `throughput.md` into
/// `args.out`, prints the Markdown table, and returns every repetition.
pub fn throughput(args: &CommonArgs, reps: Option<usize>) -> Result<Vec<ThroughputRow>> {
    let dir = OutputDir::create(&args.out)?;
    let reps = reps.unwrap_or(if args.quick { 1 } else { 5 }).max(1);
    let cases = throughput_cases(args.quick);
    let mut rows = Vec::new();
    for case in &cases {
        let path = args.inputs.join(case.file);
        let mut scenes = Vec::new();
        for m in &THROUGHPUT_METHODS {
            let mut ovr: Vec<String> = m.overrides.iter().map(|s| s.to_string()).collect();
            ovr.extend(case.overrides.iter().cloned());
            let loaded =
                load_scene(&path, &ovr).with_context(|| format!("loading {} for {}", path.display(), m.label))?;
            scenes.push(loaded);
        }
        // repetitions outermost, so a slow spell of the shared machine hits every method
        for rep in 0..reps {
            for loaded in &scenes {
                let label = method_choice(&loaded.scene).label();
                let opts = RunOptions {
                    no_output: true,
                    progress: false,
                    ..RunOptions::default()
                };
                let (result, cpu) = with_cpu_time(|| run_loaded(loaded, &opts));
                let (cpu_s, wait_s) = (cpu.map(|c| c.0), cpu.map(|c| c.1));
                let row = match result {
                    Ok(o) => {
                        let s = &o.summary;
                        let pairs = s.extra.get("pairs").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
                        ThroughputRow {
                            case: case.name.into(),
                            method: label,
                            rep,
                            n: s.n_particles,
                            steps: s.steps,
                            wall_s: s.wall_s,
                            particle_steps_per_s: s.particle_steps_per_s,
                            list_neighbours: 2.0 * pairs / s.n_particles.max(1) as f64,
                            rebuilds: s.extra.get("rebuilds").and_then(|v| v.as_u64()).unwrap_or(0),
                            cpu_s,
                            wait_s,
                            failure: None,
                        }
                    }
                    Err(e) => ThroughputRow {
                        case: case.name.into(),
                        method: label,
                        rep,
                        n: count_particles(loaded).unwrap_or(0),
                        steps: 0,
                        wall_s: f64::NAN,
                        particle_steps_per_s: f64::NAN,
                        list_neighbours: f64::NAN,
                        rebuilds: 0,
                        cpu_s,
                        wait_s,
                        failure: Some(one_line(&e)),
                    },
                };
                eprintln!(
                    "{} {} rep {rep}: n={} {}",
                    row.case,
                    row.method,
                    row.n,
                    match &row.failure {
                        Some(f) => format!("FAILED: {f}"),
                        None => format!(
                            "{} steps, {:.2} s, {:.3e} particle-steps/s",
                            row.steps, row.wall_s, row.particle_steps_per_s
                        ),
                    }
                );
                rows.push(row);
            }
        }
    }
    write_atomic(dir.path("throughput.csv"), throughput_csv(&rows).as_bytes())?;
    let md = throughput_markdown(&cases, &rows, reps);
    write_atomic(dir.path("throughput.md"), md.as_bytes())?;
    print!("{md}");
    Ok(rows)
}

fn throughput_csv(rows: &[ThroughputRow]) -> String {
    let header = [
        "case",
        "method",
        "rep",
        "n",
        "steps",
        "wall_s",
        "particle_steps_per_s",
        "list_neighbours",
        "rebuilds",
        "cpu_s",
        "wait_s",
        "status",
        "message",
    ]
    .map(String::from);
    let records = rows.iter().map(|r| {
        [
            r.case.clone(),
            r.method.clone(),
            r.rep.to_string(),
            r.n.to_string(),
            r.steps.to_string(),
            format!("{:.4}", r.wall_s),
            format!("{:.4e}", r.particle_steps_per_s),
            format!("{:.2}", r.list_neighbours),
            r.rebuilds.to_string(),
            opt(r.cpu_s, |c| format!("{c:.4}")),
            opt(r.wait_s, |c| format!("{c:.4}")),
            if r.failure.is_some() { "failed" } else { "ok" }.to_string(),
            r.failure.clone().unwrap_or_default(),
        ]
    });
    csv_text(std::iter::once(header).chain(records))
}

fn throughput_markdown(cases: &[ThroughputCase], rows: &[ThroughputRow], reps: usize) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "### Throughput (one core, stepping loop only; median of {reps} repetitions)\n"
    );
    s.push_str(
        "| case | method | N | steps | list neighbours | rebuilds/step | median wall s | median particle-steps/s \
         | min – max | spread | ns / particle-step | particle-steps per on-CPU s | waiting for a CPU |\n",
    );
    s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for case in cases {
        let mut labels: Vec<&str> = Vec::new();
        for r in rows.iter().filter(|r| r.case == case.name) {
            if !labels.contains(&r.method.as_str()) {
                labels.push(&r.method);
            }
        }
        for label in labels {
            let mine: Vec<&ThroughputRow> = rows
                .iter()
                .filter(|r| r.case == case.name && r.method == label)
                .collect();
            let ok: Vec<&ThroughputRow> = mine.iter().copied().filter(|r| r.failure.is_none()).collect();
            let n = mine.first().map(|r| r.n).unwrap_or(0);
            if ok.is_empty() {
                let msg = mine
                    .iter()
                    .find_map(|r| r.failure.as_deref())
                    .unwrap_or("no result")
                    .replace('|', "/");
                let _ = writeln!(
                    s,
                    "| {} ({}D) | {label} | {n} | – | – | – | – | **failed**: {msg} | | | | | |",
                    case.name, case.dim
                );
                continue;
            }
            let rates: Vec<f64> = ok.iter().map(|r| r.particle_steps_per_s).collect();
            let walls: Vec<f64> = ok.iter().map(|r| r.wall_s).collect();
            let med = median(&rates);
            let lo = rates.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = rates.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let steps = ok[0].steps;
            let nb = median(&ok.iter().map(|r| r.list_neighbours).collect::<Vec<_>>());
            let rb = median(
                &ok.iter()
                    .map(|r| r.rebuilds as f64 / r.steps.max(1) as f64)
                    .collect::<Vec<_>>(),
            );
            let failed = mine.len() - ok.len();
            // on-CPU rate: set-up is inside cpu_s, so this is a lower bound of the loop's rate
            let cpu_rate = median(
                &ok.iter()
                    .filter_map(|r| r.cpu_s.map(|c| r.n as f64 * r.steps as f64 / c))
                    .collect::<Vec<_>>(),
            );
            let wait = median(
                &ok.iter()
                    .filter_map(|r| r.cpu_s.zip(r.wait_s).map(|(c, w)| 100.0 * w / (c + w)))
                    .collect::<Vec<_>>(),
            );
            let _ = writeln!(
                s,
                "| {} ({}D) | {label}{} | {n} | {steps} | {nb:.1} | {rb:.2} | {:.2} | {med:.3e} | {lo:.3e} – {hi:.3e} | {:.0} % | {:.0} | {cpu_rate:.3e} | {wait:.0} % |",
                case.name,
                case.dim,
                if failed > 0 {
                    format!(" ({failed} failed)")
                } else {
                    String::new()
                },
                median(&walls),
                100.0 * (hi - lo) / med,
                1e9 / med
            );
        }
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observed_order_recovers_a_power_law() {
        // E = C h^2 with h ∝ N^(-1/2) in 2D: quadrupling N halves h and quarters E, so the
        // order is exactly 2 (up to rounding, 1e-12).
        assert!((observed_order(4.0e-2, 1.0e-2, 1000, 4000, 2) - 2.0).abs() < 1e-12);
        // 1D, doubling N and halving E: order 1
        assert!((observed_order(1.0, 0.5, 100, 200, 1) - 1.0).abs() < 1e-12);
        // an error that grows with resolution gives a negative order
        assert!(observed_order(1.0, 2.0, 100, 200, 1) < 0.0);
    }

    #[test]
    fn fitted_order_is_the_slope_of_exact_power_laws() {
        // E = 3 h^1.5 in 3D over four levels: the least-squares slope is exactly 1.5 (1e-12).
        let pts: Vec<(usize, f64)> = [1000usize, 8000, 64000, 512000]
            .iter()
            .map(|&n| (n, 3.0 * (n as f64).powf(-1.5 / 3.0)))
            .collect();
        let p = fitted_order(&pts, 3).expect("four positive points");
        assert!((p - 1.5).abs() < 1e-12, "{p}");
        assert_eq!(fitted_order(&pts[..1], 3), None);
        assert_eq!(fitted_order(&[(10, 1.0), (20, 0.0)], 1), None);
    }

    #[test]
    fn median_ignores_non_finite_values() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[f64::NAN, 5.0]), 5.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        let text = crate::output::csv::csv_text([["a, \"b\"", "plain", "", "1.5e0"]]);
        assert_eq!(text, "\"a, \"\"b\"\"\",plain,,1.5e0\n");
    }
}
