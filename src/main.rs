//! `csph` command line: `csph run SCENE --out DIR [--set key=value ...] [--cells N ...]`,
//! `csph resume DIR`, `csph check SCENE`.
//!
//! `csph run SCENE --cells M --emulate-ranks P --network MODEL` runs the cells on P emulated
//! ranks; built with `--features mpi`, `mpirun -np P csph run SCENE [--cells M]` runs them on
//! P MPI ranks (default one cell per rank; rank 0 writes the outputs). A build without MPI
//! refuses to run as several tasks of a launcher (each would run the whole job).
//!
//! Batch jobs: SIGTERM and SIGUSR1 (and `--checkpoint-signal`) make a run checkpoint at the
//! next step boundary and exit with status 75 ("checkpointed, resume me"); a second signal
//! exits at once. `--time-limit` does the same before a wall-clock budget runs out.

use anyhow::{Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use csph::driver::Checkpointed;
use csph::parallel::{ParallelOptions, ParallelOutcome, run_parallel_on_rank};
use csph::resume::{ResumeOptions, Resumed};
use csph::run::{RunOptions, RunOutcome, run_loaded};
use csph::scene::{DecompositionSpec, LoadedScene, SetArg, parse_placement};
use csph_runtime::DecompositionConfig;
use csph_runtime::emulate::{Emulation, NetworkModel};
use csph_runtime::stop::{EXIT_CHECKPOINTED, StopRule};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "csph", version, about = "Contact SPH for shocks, jets, spall and fracture")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `--decomposition`: how the generators move.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    /// Fixed generators.
    Static,
    /// σ = 0: the cells follow the matter.
    Flow,
    /// Follow the matter and balance the load (σ > 0).
    Balance,
}

/// `--balance-method`: how the balancer moves generators.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum BalanceMethodArg {
    /// The cell's own extent as the length scale, a relative limit on pair moves,
    /// second-order diffusion.
    Extent,
    /// One diffusion step, capped at a quarter of the nearest-generator distance.
    Nearest,
}

/// `--balance-load`: what the balancer counts as a cell's load.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum BalanceLoadArg {
    /// Compute time over the window's time.
    Compute,
    /// Compute + exchange (packing, encoding, unpacking messages).
    Busy,
    /// Own pairs + weighted halo pairs and particles: no timing, so reproducible.
    Pairs,
}

/// `--late-rebuild`: which rebuilds the pipelined time step may do late.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum LateRebuildArg {
    /// None.
    #[value(alias = "false")]
    Off,
    /// The balancing windows' generator moves.
    Moves,
    /// The skin test's too.
    #[value(alias = "true")]
    All,
}

/// `--exchange`: how the cells order pair passes and halo exchanges.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum ExchangeArg {
    /// Own pairs while the halos travel, then the halo pairs.
    #[value(name = "inner_first", alias = "inner-first")]
    InnerFirst,
    /// Every halo awaited before any pair.
    Blocking,
    /// Blocking, and a barrier of every cell after each exchange.
    #[value(name = "bulk_synchronous", alias = "bulk-synchronous")]
    BulkSynchronous,
}

/// `--replace-by`: what re-placement weighs a cell by.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum ReplaceByArg {
    /// Its measured compute time.
    Compute,
    /// Its particle count (the moves do not depend on timings).
    Particles,
}

/// `--replace`: `off`, `on` or a fraction, as the value of `decomposition.replace`.
fn replace_value(s: &str) -> Result<String, String> {
    match s {
        "off" | "false" => Ok("false".into()),
        "on" | "true" => Ok("true".into()),
        _ => s
            .parse::<f64>()
            .map(toml_f64)
            .map_err(|_| format!("'{s}': expected off, on or a fraction in [0, 1)")),
    }
}

/// `W_HALO,W_PARTICLE`: two numbers (their range is checked with the rest of the
/// decomposition), as the TOML array of `decomposition.balance_weights`.
fn weights_value(s: &str) -> Result<String, String> {
    let v: Vec<&str> = s.split(',').map(str::trim).collect();
    match v.as_slice() {
        [a, b] => {
            let num = |x: &str| x.parse::<f64>().map_err(|_| format!("'{s}': '{x}' is not a number"));
            Ok(format!("[{}, {}]", toml_f64(num(a)?), toml_f64(num(b)?)))
        }
        _ => Err(format!("'{s}': expected two numbers, W_HALO,W_PARTICLE")),
    }
}

/// A number as TOML text that reads back to the same `f64`.
fn toml_f64(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else {
        // shortest round-trip form; `inf`, `-inf` and `1e-7` are TOML too
        format!("{x:?}")
    }
}

/// The name of a ValueEnum value, as the scene key takes it.
fn enum_value(v: impl ValueEnum) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

/// Decomposition flags. Each is an alias of `--set decomposition.KEY=VALUE` (the key is
/// named in brackets) and so overrides that key of the scene's `[decomposition]` table, with
/// the scene's checks and errors; defaults apply when neither gives it.
#[derive(Args, Clone, Debug)]
struct DecompositionArgs {
    /// Number of Voronoi cells (actors) [decomposition.cells]. Without it (here or in the
    /// scene) the single-cell driver runs.
    #[arg(long)]
    cells: Option<usize>,
    /// Worker threads of the runtime, default 1 [decomposition.threads].
    #[arg(long)]
    threads: Option<usize>,
    /// How generators move, default static [decomposition.mode].
    #[arg(long, value_name = "MODE")]
    decomposition: Option<ModeArg>,
    /// Weight σ of the balancing term, in [0, 1] (balance mode), default 0
    /// [decomposition.sigma].
    #[arg(long)]
    sigma: Option<f64>,
    /// Steps between load measurements and generator moves, default 10
    /// [decomposition.balance_every].
    #[arg(long, value_name = "STEPS")]
    balance_every: Option<u64>,
    /// Close a balancing window early, after at least half its steps, once the cells'
    /// compute over it has a max/mean above this (> 1; 0: never), default 0
    /// [decomposition.balance_trigger].
    #[arg(long, value_name = "IMBALANCE")]
    balance_trigger: Option<f64>,
    /// Balancing gain κ in (0, 1]: Δg_ij = κ (L_i − L_j)/(L_i + L_j) r_ij, default 0.25
    /// [decomposition.balance_gain].
    #[arg(long, value_name = "KAPPA")]
    balance_gain: Option<f64>,
    /// How the balancer moves generators (balance mode), default extent
    /// [decomposition.balance_method].
    #[arg(long, value_name = "METHOD")]
    balance_method: Option<BalanceMethodArg>,
    /// What the balancer counts as a cell's load (balance mode; `pairs` weighs halo pairs and
    /// particles by --balance-weights), default compute [decomposition.balance_load].
    #[arg(long, value_name = "LOAD")]
    balance_load: Option<BalanceLoadArg>,
    /// Weights of a halo pair and of a particle against an own pair in the `pairs` load,
    /// e.g. `1.0,1.0`, default 1.0,1.0 [decomposition.balance_weights].
    #[arg(long, value_name = "W_HALO,W_PARTICLE", value_parser = |s: &str| weights_value(s).map(|_| s.to_string()))]
    balance_weights: Option<String>,
    /// Second-order diffusion weight β of the `extent` method, in [1, 2); 1 = first order,
    /// default 1.5 [decomposition.balance_momentum].
    #[arg(long, value_name = "BETA")]
    balance_momentum: Option<f64>,
    /// Steps a generator move may wait for the next rebuild the skin test asks for, instead
    /// of forcing one of its own (0: at once), default 0 [decomposition.balance_defer].
    #[arg(long, value_name = "STEPS")]
    balance_defer: Option<u64>,
    /// Steps between checkpoints (0: none); `csph resume DIR` continues from the last,
    /// default 0 [decomposition.checkpoint_every].
    #[arg(long, value_name = "STEPS")]
    checkpoint_every: Option<u64>,
    /// Initial generators: `grid` (a lattice over the particles' bounding box), `domain` (a
    /// lattice over the scene's whole domain box: cells without matter start empty), `counts`
    /// (the centroids of an equal-count recursive bisection of the particles: a start
    /// balanced on particle counts), `crowded:F` (the grid squeezed into the first fraction F
    /// of the box along x, a deliberate imbalance) or `wave:A` (the grid distorted along x so
    /// that cell widths range over 1 ± A times the mean), default grid
    /// [decomposition.placement].
    #[arg(long)]
    placement: Option<String>,
    /// Steps recorded in trace.json, default 200 [decomposition.trace_steps].
    #[arg(long, value_name = "STEPS")]
    trace_steps: Option<u64>,
    /// Fan-out of the tree that carries commands, reports and rebuild rounds between the
    /// coordinator and the cells (0: flat, every cell talks to the coordinator), default 16
    /// [decomposition.tree_fanout].
    #[arg(long, value_name = "FANOUT")]
    tree_fanout: Option<usize>,
    /// Margin of a rebuild's halo-band hint over the band of the last step (≥ 1; 0: no hint):
    /// the cells then send their link needs with their geometry report, one round instead of
    /// two where the band has not grown past it, default 1.1 [decomposition.band_hint].
    #[arg(long, value_name = "MARGIN")]
    band_hint: Option<f64>,
    /// Late rebuilds with the pipelined time step: `moves` rebuilds the balancing windows'
    /// generator moves at the end of a step, their links round running during its force
    /// pass; `all` the skin test's too, where it is predicted to fail at the next step's
    /// drift; default off [decomposition.late_rebuild].
    #[arg(long, value_name = "WHICH")]
    late_rebuild: Option<LateRebuildArg>,
    /// How the cells order pair passes and halo exchanges (results are bitwise the same):
    /// `inner_first` computes the own pairs while the halos travel, `blocking` awaits every
    /// halo first, `bulk_synchronous` adds a barrier of every cell after each exchange;
    /// default inner_first [decomposition.exchange].
    #[arg(long, value_name = "STRATEGY")]
    exchange: Option<ExchangeArg>,
    /// Re-placing cells on ranks at balancing steps (MPI or emulated ranks): `off`, `on`, or
    /// a fraction F in [0, 1): move cells when the heaviest rank's compute would fall by at
    /// least F, default 0.05 [decomposition.replace].
    #[arg(long, value_name = "F", value_parser = |s: &str| replace_value(s).map(|_| s.to_string()))]
    replace: Option<String>,
    /// What re-placement weighs a cell by, default compute [decomposition.replace_by].
    #[arg(long, value_name = "WEIGHT")]
    replace_by: Option<ReplaceByArg>,
    /// Emulate P ranks in this process (cells placed on them by position; every message
    /// charged a modelled network cost; timings in virtual time). Without --cells: one cell
    /// per rank.
    #[arg(long, value_name = "P")]
    emulate_ranks: Option<usize>,
    /// Network of the emulated ranks: a preset (ib-hdr, ib-edr, ethernet-10g, shm, ideal),
    /// a preset with changes (`ib-hdr,L=2`) or `custom,L=..,o=..,g=..,bw=..,eager=..`
    /// (L, o, g in µs; bw in GB/s; eager limit in bytes). Messages between ranks are really
    /// encoded and decoded, and the measured CPU time charged (every network but `ideal`);
    /// `encode=0` turns that off, `encode=1` on; `progress=F` gives each rank's MPI progress
    /// thread a share F of its core (default 0). Needs --emulate-ranks; default ib-hdr.
    #[arg(long, value_name = "MODEL")]
    network: Option<String>,
}

/// One decomposition flag as given: the flag, its value as typed, the scene key and the
/// value as TOML text.
struct FlagSet {
    flag: &'static str,
    shown: String,
    key: &'static str,
    value: String,
}

impl DecompositionArgs {
    fn emulation(&self) -> Result<Option<Emulation>> {
        let Some(ranks) = self.emulate_ranks else {
            return Ok(None);
        };
        if ranks == 0 {
            bail!("--emulate-ranks 0: at least one rank is needed");
        }
        let network = NetworkModel::parse(self.network.as_deref().unwrap_or("ib-hdr"))?;
        Ok(Some(Emulation { ranks, network }))
    }

    /// The decomposition flags given on the command line, each with the scene key it sets.
    fn given(&self) -> Vec<FlagSet> {
        fn num<T: ToString>(v: &Option<T>) -> Option<(String, String)> {
            v.as_ref().map(|x| (x.to_string(), x.to_string()))
        }
        fn float(v: &Option<f64>) -> Option<(String, String)> {
            v.map(|x| (x.to_string(), toml_f64(x)))
        }
        fn choice(v: Option<impl ValueEnum>) -> Option<(String, String)> {
            v.map(|x| {
                let name = enum_value(x);
                (name.clone(), format!("{name:?}"))
            })
        }
        let quoted = |v: &Option<String>| v.as_ref().map(|x| (x.clone(), format!("{x:?}")));
        // checked by their value parsers already
        let converted = |v: &Option<String>, f: fn(&str) -> Result<String, String>| {
            v.as_ref().map(|x| (x.clone(), f(x).unwrap_or_else(|_| x.clone())))
        };
        let all = [
            ("--cells", "cells", num(&self.cells)),
            ("--threads", "threads", num(&self.threads)),
            ("--decomposition", "mode", choice(self.decomposition)),
            ("--sigma", "sigma", float(&self.sigma)),
            ("--balance-every", "balance_every", num(&self.balance_every)),
            ("--balance-trigger", "balance_trigger", float(&self.balance_trigger)),
            ("--balance-gain", "balance_gain", float(&self.balance_gain)),
            ("--balance-method", "balance_method", choice(self.balance_method)),
            ("--balance-load", "balance_load", choice(self.balance_load)),
            (
                "--balance-weights",
                "balance_weights",
                converted(&self.balance_weights, weights_value),
            ),
            ("--balance-momentum", "balance_momentum", float(&self.balance_momentum)),
            ("--balance-defer", "balance_defer", num(&self.balance_defer)),
            ("--checkpoint-every", "checkpoint_every", num(&self.checkpoint_every)),
            ("--placement", "placement", quoted(&self.placement)),
            ("--trace-steps", "trace_steps", num(&self.trace_steps)),
            ("--tree-fanout", "tree_fanout", num(&self.tree_fanout)),
            ("--band-hint", "band_hint", float(&self.band_hint)),
            ("--late-rebuild", "late_rebuild", choice(self.late_rebuild)),
            ("--exchange", "exchange", choice(self.exchange)),
            ("--replace", "replace", converted(&self.replace, replace_value)),
            ("--replace-by", "replace_by", choice(self.replace_by)),
        ];
        all.into_iter()
            .filter_map(|(flag, key, v)| {
                v.map(|(shown, value)| FlagSet {
                    flag,
                    shown,
                    key,
                    value,
                })
            })
            .collect()
    }

    /// The flags as `--set decomposition.KEY=VALUE` overrides, after the user's own `--set`s.
    fn set_args(&self, sets: &[String]) -> Vec<SetArg> {
        let mut all: Vec<SetArg> = sets.iter().map(SetArg::set).collect();
        all.extend(self.given().into_iter().map(|f| {
            SetArg::alias(
                &format!("decomposition.{}", f.key),
                &f.value,
                format!("{} {}", f.flag, f.shown),
            )
        }));
        all
    }

    /// Loads the scene with the user's `--set`s and the decomposition flags; refuses the flags
    /// that only the parallel runtime reads when it does not run (no cells here or in the
    /// scene, and one MPI rank: `ranks`).
    fn load(&self, scene: &Path, sets: &[String], ranks: usize) -> Result<LoadedScene> {
        let plain = csph::scene::load_scene(scene, sets)?;
        if self.network.is_some() && self.emulate_ranks.is_none() {
            bail!("--network models the network of emulated ranks: it needs --emulate-ranks P");
        }
        let spec = plain.scene.decomposition.clone().unwrap_or_default();
        let parallel = self.cells.or(spec.cells).or(self.emulate_ranks).is_some() || ranks > 1;
        if !parallel {
            // checkpoints are both drivers'
            let flags: Vec<&str> = self
                .given()
                .iter()
                .map(|f| f.flag)
                .filter(|f| !matches!(*f, "--cells" | "--checkpoint-every"))
                .collect();
            if !flags.is_empty() {
                bail!(
                    "{} only {} the parallel runtime, which runs with --cells N (N = 1 is fine) or \
                     a [decomposition] table with `cells`; without it the single-cell driver runs \
                     and would ignore {}",
                    flags.join(", "),
                    if flags.len() == 1 { "applies to" } else { "apply to" },
                    if flags.len() == 1 { "it" } else { "them" }
                );
            }
        }
        if self.given().is_empty() {
            return Ok(plain);
        }
        Ok(csph::scene::load_scene_with(scene, &self.set_args(sets))?)
    }

    /// The decomposition: the scene's `[decomposition]` keys (the flags among them) over
    /// defaults; `None` runs the single-cell driver. Without `cells`, emulated ranks or MPI
    /// ranks (`ranks` > 1) get one cell each.
    fn config(&self, scene: Option<&DecompositionSpec>, ranks: usize) -> Result<Option<DecompositionConfig>> {
        let spec = scene.cloned().unwrap_or_default();
        let defaults = DecompositionConfig::default();
        let Some(cells) = spec.cells.or(self.emulate_ranks).or((ranks > 1).then_some(ranks)) else {
            return Ok(None);
        };
        let placement = match spec.placement.as_deref() {
            Some(p) => parse_placement(p).map_err(|e| anyhow::anyhow!("placement {e}"))?,
            None => defaults.placement,
        };
        Ok(Some(DecompositionConfig {
            cells,
            threads: spec.threads.unwrap_or(defaults.threads),
            mode: spec.mode.unwrap_or(defaults.mode),
            sigma: spec.sigma.unwrap_or(defaults.sigma),
            balance_every: spec.balance_every.unwrap_or(defaults.balance_every),
            balance_trigger: spec.balance_trigger.unwrap_or(defaults.balance_trigger),
            balance_gain: spec.balance_gain.unwrap_or(defaults.balance_gain),
            balance_method: spec.balance_method.unwrap_or(defaults.balance_method),
            balance_load: spec.balance_load.unwrap_or(defaults.balance_load),
            balance_weights: spec.balance_weights.unwrap_or(defaults.balance_weights),
            balance_momentum: spec.balance_momentum.unwrap_or(defaults.balance_momentum),
            balance_defer: spec.balance_defer.unwrap_or(defaults.balance_defer),
            checkpoint_every: spec.checkpoint_every.unwrap_or(0),
            placement,
            trace_steps: spec.trace_steps.unwrap_or(defaults.trace_steps),
            replace: spec.replace.map_or(defaults.replace, |r| r.threshold()),
            replace_by: spec.replace_by.unwrap_or(defaults.replace_by),
            tree_fanout: spec.tree_fanout.unwrap_or(defaults.tree_fanout),
            band_hint: spec.band_hint.unwrap_or(defaults.band_hint),
            late_rebuild: spec.late_rebuild.unwrap_or(defaults.late_rebuild),
            exchange: spec.exchange.unwrap_or(defaults.exchange),
        }))
    }
}

/// Batch-job flags of `run` and `resume`.
#[derive(Args, Clone, Debug, Default)]
struct BatchArgs {
    /// Wall-clock budget of this job: checkpoint and exit with status 75 before it runs out,
    /// with a margin measured from the step and checkpoint times. Seconds (`3600`, `90s`),
    /// minutes or hours (`90m`, `2h`), or Slurm's `[D-]HH:MM:SS` / `MM:SS`.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    time_limit: Option<std::time::Duration>,
    /// Another signal that asks for a checkpoint and a stop, besides SIGTERM and SIGUSR1
    /// (e.g. `USR2`, `INT`, `HUP`, `XCPU` or a number).
    #[arg(long, value_name = "SIGNAL", value_parser = parse_signal)]
    checkpoint_signal: Option<i32>,
}

impl BatchArgs {
    /// The stop rule, with its signal handlers installed: the first signal asks for a
    /// checkpoint at the next step boundary, a second one exits at once (status 1).
    fn stop_rule(&self) -> Result<StopRule> {
        let rule = StopRule::new(self.time_limit);
        let flag = rule.signal_flag();
        let mut signals = vec![signal_hook::consts::SIGTERM, signal_hook::consts::SIGUSR1];
        signals.extend(self.checkpoint_signal);
        for sig in signals {
            signal_hook::flag::register_conditional_shutdown(sig, 1, flag.clone())
                .and_then(|_| signal_hook::flag::register(sig, flag.clone()))
                .map_err(|e| anyhow::anyhow!("signal {sig}: cannot install its handler: {e}"))?;
        }
        Ok(rule)
    }
}

/// A duration: seconds (`3600`, `90s`), `90m`, `2h`, or `[D-]HH:MM:SS` / `MM:SS`.
fn parse_duration(s: &str) -> Result<std::time::Duration, String> {
    let bad = || format!("{s:?}: not a duration (3600, 90s, 90m, 2h, HH:MM:SS or D-HH:MM:SS)");
    let t = s.trim();
    let seconds = if t.contains(':') {
        let (days, clock) = match t.split_once('-') {
            Some((d, c)) => (d.parse::<u64>().map_err(|_| bad())?, c),
            None => (0, t),
        };
        let parts: Vec<u64> = clock
            .split(':')
            .map(|p| p.parse::<u64>().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        let hms = match parts.as_slice() {
            [m, s] => m * 60 + s,
            [h, m, s] => h * 3600 + m * 60 + s,
            _ => return Err(bad()),
        };
        (days * 86400 + hms) as f64
    } else {
        let (num, unit) = match t.char_indices().find(|(_, c)| c.is_ascii_alphabetic()) {
            Some((k, _)) => t.split_at(k),
            None => (t, "s"),
        };
        let x: f64 = num.trim().parse().map_err(|_| bad())?;
        x * match unit {
            "s" => 1.0,
            "m" | "min" => 60.0,
            "h" => 3600.0,
            "d" => 86400.0,
            _ => return Err(bad()),
        }
    };
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!("{s:?}: a time limit must be positive"));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// A signal by name (`USR2`, `SIGUSR2`) or number.
fn parse_signal(s: &str) -> Result<i32, String> {
    use signal_hook::consts as c;
    if let Ok(n) = s.parse::<i32>() {
        return if signal_hook::consts::FORBIDDEN.contains(&n) || n <= 0 {
            Err(format!("signal {n} cannot be caught"))
        } else {
            Ok(n)
        };
    }
    let name = s.trim().to_ascii_uppercase();
    let name = name.strip_prefix("SIG").unwrap_or(&name);
    Ok(match name {
        "TERM" => c::SIGTERM,
        "USR1" => c::SIGUSR1,
        "USR2" => c::SIGUSR2,
        "INT" => c::SIGINT,
        "HUP" => c::SIGHUP,
        "QUIT" => c::SIGQUIT,
        "ALRM" => c::SIGALRM,
        "XCPU" => c::SIGXCPU,
        _ => {
            return Err(format!(
                "{s:?}: not a signal this build knows (TERM, USR1, USR2, INT, HUP, QUIT, ALRM, XCPU or a number)"
            ));
        }
    })
}

#[derive(Subcommand)]
enum Command {
    /// Benchmarks (not tests): `precision` runs Sod, Sedov 2D and Noh 2D at several
    /// resolutions for every method and writes a CSV and work-precision PNGs; `throughput`
    /// measures particle-steps per second on one core.
    Bench {
        #[command(flatten)]
        args: csph::bench::BenchArgs,
    },
    /// Run a scene and write its outputs into DIR.
    Run {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Override any scene key: `--set method.order=1 --set lattice.spacing=0.001`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Reuse an output folder that holds another run's outputs: remove the files a run
        /// writes there (used.toml, summary.json, snapshots, profiles, probes, checkpoint, ...)
        /// first. Other files are kept; a folder that does not look like a csph output folder
        /// is refused even so.
        #[arg(long)]
        overwrite: bool,
        #[command(flatten)]
        decomposition: Box<DecompositionArgs>,
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Continue a run from the checkpoint in DIR (written with --checkpoint-every, on a
    /// signal or at --time-limit), by default as it ran; on other cells, threads or ranks
    /// the particles are decomposed afresh.
    Resume {
        /// The run's output folder.
        dir: PathBuf,
        /// Worker threads of the runtime (default: as stored).
        #[arg(long)]
        threads: Option<usize>,
        /// Cells of the runtime (default: as stored; a single-cell run stays single-cell).
        #[arg(long)]
        cells: Option<usize>,
        /// Continue on the single-cell driver.
        #[arg(long, conflicts_with_all = ["cells", "emulate_ranks", "threads"])]
        single_cell: bool,
        /// Emulate P ranks (as for `run`).
        #[arg(long, value_name = "P")]
        emulate_ranks: Option<usize>,
        /// Network of the emulated ranks (as for `run`; needs --emulate-ranks).
        #[arg(long, value_name = "MODEL", requires = "emulate_ranks")]
        network: Option<String>,
        /// Steps between checkpoints (default: as stored).
        #[arg(long, value_name = "STEPS")]
        checkpoint_every: Option<u64>,
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Load and validate a scene (and build its particles) without running it.
    Check {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Overrides, as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    // several tasks of a launcher must share one MPI world, or each would run the whole job
    let launch = csph_runtime::launcher::detect();
    #[cfg(not(feature = "mpi"))]
    if let Some(why) = launch.as_ref().and_then(|l| l.refuse_without_mpi()) {
        eprintln!("error: {why}");
        return ExitCode::FAILURE;
    }
    #[cfg(feature = "mpi")]
    let world = match csph_runtime::mpi::init_if_launched() {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: MPI: {e}");
            return ExitCode::FAILURE;
        }
    };
    #[cfg(feature = "mpi")]
    if let (Some(w), Some(why)) = (
        world,
        launch
            .as_ref()
            .and_then(|l| world.and_then(|w| l.refuse_world(w.size()))),
    ) {
        eprintln!("error: {why}");
        w.finalize();
        return ExitCode::FAILURE;
    }
    let result = real_main();
    // a run stopped early with a checkpoint: its own status, and the line that says so
    let result = match result {
        Err(e) if e.downcast_ref::<Checkpointed>().is_some() => {
            if csph_runtime::Distribution::from_environment().rank() == 0 {
                eprintln!("{}", csph::scene::error::escape_controls(&format!("{e:#}")));
            }
            Ok(ExitCode::from(EXIT_CHECKPOINTED))
        }
        r => r,
    };
    #[cfg(feature = "mpi")]
    if let Some(w) = world {
        return match result {
            Ok(code) => {
                w.finalize();
                code
            }
            Err(e) => {
                // one write, so that the ranks' lines do not interleave in mpirun's output
                let line = format!(
                    "error (rank {} of {}): {}\n",
                    w.rank(),
                    w.size(),
                    csph::scene::error::escape_controls(&format!("{e:#}"))
                );
                {
                    use std::io::Write;
                    let _ = std::io::stderr().lock().write_all(line.as_bytes());
                }
                // wait for the other ranks (they stop too: the coordinator aborts every
                // actor), then finalise; abort the job if they do not come
                w.fail(std::time::Duration::from_secs(20));
                ExitCode::FAILURE
            }
        };
    }
    match result {
        Ok(code) => code,
        Err(e) => {
            // a user's string in the message is echoed with its control characters escaped
            eprintln!("error: {}", csph::scene::error::escape_controls(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// Ranks of the MPI job this process is part of (1 without MPI).
fn mpi_ranks() -> usize {
    #[cfg(feature = "mpi")]
    if let Some(w) = csph_runtime::mpi::world() {
        return w.size();
    }
    1
}

fn print_outcome(outcome: &RunOutcome, out: &Path) {
    let s = &outcome.summary;
    println!(
        "{}: {} particles, {} steps, {:.3} s wall, {:.3e} particle-steps/s; drift mass {:.1e} momentum {:.1e} energy {:.1e}",
        csph::scene::error::escape_controls(&s.scene),
        s.n_particles,
        s.steps,
        s.wall_s,
        s.particle_steps_per_s,
        s.mass_drift,
        s.momentum_drift,
        s.energy_drift
    );
    if let Some(v) = &outcome.validation {
        println!("validation: {v}");
    }
    println!("outputs in {}", out.display());
}

fn print_parallel(p: &ParallelOutcome) {
    let share = |r: &csph_runtime::LoadRow| {
        format!(
            "imbalance {:.2}, compute share {:.2} (load balance allows {:.2})",
            r.imbalance, r.compute_share, r.balance_bound
        )
    };
    if let (Some(a), Some(b)) = (p.load_rows.first(), p.load_rows.last()) {
        println!("load: first window {}; last window {}", share(a), share(b));
    }
    println!(
        "executor probe delay: median {:.1} µs, p99 {:.1} µs; command latency median {:.1} µs",
        p.probe_delay.median_s * 1e6,
        p.probe_delay.p99_s * 1e6,
        p.command_latency.median_s * 1e6
    );
    if let Some(em) = &p.emulation {
        let j = csph::parallel::emulation_summary(em);
        let f = |k: &str| j[k].as_f64().unwrap_or(0.0);
        println!(
            "emulated {} ranks ({} cells, network {}): predicted {:.3} ms/step (first tenth {:.3}, last tenth {:.3}), parallel efficiency {:.3}; compute share {:.3} -> {:.3}, wait {:.3} -> {:.3}; halo/own particles {:.3} -> {:.3}",
            em.ranks,
            em.cells,
            em.network.as_ref().map(|n| n.name.as_str()).unwrap_or("?"),
            f("time_per_step_s") * 1e3,
            f("time_per_step_first_s") * 1e3,
            f("time_per_step_last_s") * 1e3,
            f("efficiency"),
            f("compute_share_first"),
            f("compute_share_last"),
            f("wait_share_first"),
            f("wait_share_last"),
            em.halo_fraction_start,
            em.halo_fraction_end,
        );
    }
}

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            scene,
            out,
            set,
            quiet,
            overwrite,
            decomposition,
            batch,
        } => {
            let mut run = RunOptions {
                out: out.clone(),
                overrides: set,
                progress: !quiet,
                no_output: false,
                checkpoint_every: 0,
                stop: Some(batch.stop_rule()?),
            };
            let ranks = mpi_ranks();
            let emulate = decomposition.emulation()?;
            let loaded = decomposition.load(&scene, &run.overrides, ranks)?;
            let config = decomposition.config(loaded.scene.decomposition.as_ref(), ranks)?;
            run.checkpoint_every = loaded
                .scene
                .decomposition
                .as_ref()
                .and_then(|d| d.checkpoint_every)
                .unwrap_or(0);
            // only the rank that writes looks at the folder (under MPI the others would see
            // its used.toml)
            if csph_runtime::Distribution::from_environment().rank() == 0 {
                csph::output::prepare_run_folder(&out, overwrite)?;
            }
            match config {
                None => {
                    let outcome = run_loaded(&loaded, &run)?;
                    print_outcome(&outcome, &out);
                }
                Some(cfg) => {
                    let opts = ParallelOptions {
                        run,
                        decomposition: cfg,
                        halo_delay: None,
                        emulate,
                    };
                    if let Some(p) = run_parallel_on_rank(&loaded, &opts)? {
                        print_outcome(&p.outcome, &out);
                        print_parallel(&p);
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { args } => csph::bench::run(&args).map(|_| ExitCode::SUCCESS),
        Command::Resume {
            dir,
            threads,
            cells,
            single_cell,
            emulate_ranks,
            network,
            checkpoint_every,
            batch,
        } => {
            let emulate = match emulate_ranks {
                Some(0) => bail!("--emulate-ranks 0: at least one rank is needed"),
                Some(ranks) => Some(Emulation {
                    ranks,
                    network: NetworkModel::parse(network.as_deref().unwrap_or("ib-hdr"))?,
                }),
                None => None,
            };
            let opts = ResumeOptions {
                threads,
                cells,
                single_cell,
                emulate,
                checkpoint_every,
                stop: Some(batch.stop_rule()?),
                no_output: false,
            };
            match csph::resume::resume(&dir, &opts)? {
                Resumed::SingleCell(o) => print_outcome(&o, &dir),
                Resumed::Parallel(p) => {
                    print_outcome(&p.outcome, &dir);
                    print_parallel(&p);
                }
                Resumed::OtherRank => {}
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { scene, set } => {
            let loaded = csph::scene::load_scene(&scene, &set)?;
            let n = csph::run::count_particles(&loaded)?;
            println!(
                "{}: ok ({} particles, dimension {})",
                scene.display(),
                n,
                loaded.scene.dimension
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
