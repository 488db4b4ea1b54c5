//! Decomposition parameters (from the scene's `[decomposition]` table and the CLI flags).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How generators move.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Generators never move.
    Static,
    /// Generators follow their cell's centre of mass (σ = 0, "Lagrangian" cells).
    Flow,
    /// Centre-of-mass motion blended with load balancing, σ ∈ (0, 1].
    Balance,
}

impl std::str::FromStr for Mode {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "static" => Ok(Mode::Static),
            "flow" => Ok(Mode::Flow),
            "balance" => Ok(Mode::Balance),
            other => Err(ConfigError::BadMode(other.to_string())),
        }
    }
}

/// Where the initial generators go.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// A regular lattice of cells over the particles' bounding box (as square as the box allows).
    Grid,
    /// The lattice squeezed along axis 0 into the first `fraction` of the bounding box: a
    /// deliberate imbalance for the balancing test (the cells on the far side are huge).
    Crowded {
        /// Fraction of the box length along axis 0 that holds the generators, in (0, 1].
        fraction: f64,
    },
    /// The lattice distorted along axis 0 by `u -> u - (A / 2π) sin 2πu` (u the position as a
    /// fraction of the box): cell widths go smoothly from `1 - A` to `1 + A` times the mean, so
    /// the heaviest cells hold about `1 + A` times the mean load at every cell count (a
    /// deliberate imbalance that does not grow with the number of cells, unlike `Crowded`).
    Wave {
        /// Amplitude A of the distortion, in [0, 1).
        amplitude: f64,
    },
    /// A regular lattice over the scene's whole domain box on every axis, wherever the matter
    /// is: the original's static decomposition of the computational domain. Cells whose part of
    /// the box holds no matter start empty (in `static` mode they stay empty until matter flows
    /// in; the balancer pulls them towards the cells with particles).
    Domain,
    /// Start balanced on particle counts: the particles split by recursive coordinate
    /// bisection into equal-count parts, a generator at each part's centroid
    /// ([`crate::geometry::count_balanced_generators`]). The balancer's first job done before
    /// the first step, with the particle count standing in for the load (no timings exist
    /// yet).
    Counts,
}

/// What re-placement weighs a cell by.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplaceWeight {
    /// Its measured compute seconds over the balancing window (what the ranks really spend).
    #[default]
    Compute,
    /// Its particle count: where cells go then does not depend on timings, so the moves are
    /// reproducible run to run (for comparing runs, and for the tests of the moves).
    Particles,
}

impl std::str::FromStr for ReplaceWeight {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "compute" => Ok(ReplaceWeight::Compute),
            "particles" => Ok(ReplaceWeight::Particles),
            other => Err(format!("'{other}': expected compute or particles")),
        }
    }
}

/// Which rebuilds a pipelined run takes at the end of a step instead of after the next
/// drift ([`crate::message::StepCommand::late`]): a late rebuild's links round runs during
/// the step's force pass instead of holding every cell before it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LateRebuild {
    /// Every rebuild after its step's drift, behind the links round.
    #[default]
    Off,
    /// The generator moves' rebuilds (balancing windows): they are due anyway, and late
    /// they take effect one step later.
    Moves,
    /// Those and the skin test's, where the test predicted for the next step's drift fails
    /// while the one-step test holds. A list built at a step's end must also cover the next
    /// drift, so short-lived lists rebuild more often.
    All,
}

impl std::str::FromStr for LateRebuild {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "off" | "false" => Ok(LateRebuild::Off),
            "moves" => Ok(LateRebuild::Moves),
            "all" | "true" => Ok(LateRebuild::All),
            other => Err(format!("'{other}': expected off, moves or all")),
        }
    }
}

/// How a cell orders its pair passes and its halo exchanges within a step. The arithmetic is
/// the same in every strategy (own pairs, then the halo pairs link by link): only the waits
/// move, so the results are bitwise identical and a run is a control for another.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExchangeStrategy {
    /// Send the halos, compute the own pairs while they travel, then the halo pairs (and the
    /// same for the second-order gradient exchange): communication hidden behind the inner
    /// work.
    #[default]
    InnerFirst,
    /// Await every halo before any pair: nothing overlaps the exchange.
    Blocking,
    /// Blocking, and a barrier of every cell after each exchange (through the coordinator),
    /// the bulk-synchronous pattern of a code that calls a collective between phases.
    BulkSynchronous,
}

impl std::str::FromStr for ExchangeStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "inner_first" | "inner-first" => Ok(ExchangeStrategy::InnerFirst),
            "blocking" => Ok(ExchangeStrategy::Blocking),
            "bulk_synchronous" | "bulk-synchronous" => Ok(ExchangeStrategy::BulkSynchronous),
            other => Err(format!("'{other}': expected inner_first, blocking or bulk_synchronous")),
        }
    }
}

impl ExchangeStrategy {
    /// Its name in scenes and tables.
    pub fn name(self) -> &'static str {
        match self {
            ExchangeStrategy::InnerFirst => "inner_first",
            ExchangeStrategy::Blocking => "blocking",
            ExchangeStrategy::BulkSynchronous => "bulk_synchronous",
        }
    }
}

/// How the balancer moves the generators in balance mode (flow mode always uses `nearest`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BalanceMethod {
    /// One first-order diffusion step per window, each move capped at a quarter of the
    /// distance to the nearest linked generator (the method up to session 5; slow from a
    /// crowded start: crowded generators barely move).
    Nearest,
    /// The same diffusion with the cell's own extent (its particles' RMS radius) as the
    /// length scale of a huge cell's move, a relative limit (a linked pair changes its
    /// separation by at most half) instead of the absolute cap, and second-order diffusion
    /// with weight `balance_momentum` (see `geometry::balance_shifts_extent`).
    #[default]
    Extent,
}

impl std::str::FromStr for BalanceMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "nearest" => Ok(BalanceMethod::Nearest),
            "extent" => Ok(BalanceMethod::Extent),
            other => Err(format!("'{other}': expected extent or nearest")),
        }
    }
}

/// What the balancer counts as a cell's load `L = t / t_total` over a window.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BalanceLoad {
    /// `t` = compute time (the original code's load).
    #[default]
    Compute,
    /// `t` = compute + exchange time (packing, encoding, unpacking messages): the time a
    /// cell is busy. With compute balanced, a cell with more boundary still takes longer per
    /// step than one with less, and its neighbours wait for it; this balances that too.
    Busy,
    /// `t` = a count of the cell's work, no timing: own pairs + `w_h` halo pairs + `w_n`
    /// particles summed over the window's steps ([`DecompositionConfig::balance_weights`]),
    /// over the mean of the cells. Free of timing noise, and the same in every run, so a
    /// balanced run is reproducible.
    Pairs,
}

impl std::str::FromStr for BalanceLoad {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "compute" => Ok(BalanceLoad::Compute),
            "busy" => Ok(BalanceLoad::Busy),
            "pairs" => Ok(BalanceLoad::Pairs),
            other => Err(format!("'{other}': expected compute, busy or pairs")),
        }
    }
}

/// Everything the runtime needs to know about the decomposition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecompositionConfig {
    /// Number of Voronoi cells (actors), ≥ 1; independent of `threads`.
    pub cells: usize,
    /// Worker threads of the executor, ≥ 1.
    pub threads: usize,
    /// How generators move.
    pub mode: Mode,
    /// Weight σ of the balancing term (must be in [0, 1]; 0 in `flow` mode).
    pub sigma: f64,
    /// Steps between load measurements / generator moves (≥ 1).
    pub balance_every: u64,
    /// Early window: a balancing window closes before its `balance_every` steps, after at
    /// least half of them, once the cells' compute over it has a max/mean above this (> 1;
    /// 0: never, windows every K steps). Lets a long window follow a load that changes fast.
    #[serde(default)]
    pub balance_trigger: f64,
    /// Fraction κ of the generator distance a unit load difference moves a generator:
    /// `Δg_ij = κ (L_i − L_j)/(L_i + L_j) r_ij`.
    pub balance_gain: f64,
    /// How the balancer moves the generators (balance mode).
    #[serde(default)]
    pub balance_method: BalanceMethod,
    /// What the balancer counts as load (balance mode).
    #[serde(default)]
    pub balance_load: BalanceLoad,
    /// Weights `[w_h, w_n]` of a halo pair and of a particle against an own pair in the
    /// `pairs` load (≥ 0, finite).
    #[serde(default = "default_balance_weights")]
    pub balance_weights: [f64; 2],
    /// Weight β of the second-order diffusion of the `extent` method, in [1, 2): the balancing
    /// move is `β ×` the diffusion step `+ (β − 1) ×` the previous window's; 1 = first order.
    #[serde(default = "default_momentum")]
    pub balance_momentum: f64,
    /// Steps a window's generator move may wait for the next rebuild the skin test asks for
    /// (0: the move is applied at once, with a rebuild of its own). A move that waits is
    /// replaced by the next window's, computed from the generators the cells still have, and
    /// the matter's flow keeps accumulating until a move is applied; one that has waited this
    /// long forces its rebuild. Saves the rebuilds a move would add to the skin's.
    #[serde(default)]
    pub balance_defer: u64,
    /// Steps between checkpoints (0 = none).
    pub checkpoint_every: u64,
    /// Initial generator placement.
    pub placement: Placement,
    /// Steps recorded in the trace (the first ones), 0 = no trace.
    pub trace_steps: u64,
    /// Re-placing cells on ranks (runs on several ranks, real or emulated): at a balancing
    /// step the coordinator places the cells again by generator position, weighted by their
    /// measured compute time, and moves the cells whose rank changes when the heaviest rank's
    /// compute would fall by at least this fraction, in [0, 1); `None`: cells keep their
    /// first rank.
    pub replace: Option<f64>,
    /// What re-placement weighs a cell by.
    pub replace_by: ReplaceWeight,
    /// Fan-out of the combining tree that carries commands, reports and the rebuild rounds
    /// between the coordinator and the cells ([`crate::tree`]): ≥ 2, or 0 for a flat tree
    /// (every cell talks to the coordinator). Results do not depend on it.
    pub tree_fanout: usize,
    /// Margin of the halo-band hint of a rebuild step over the band from the cells' last
    /// reported smoothing lengths (≥ 1; 0: no hint). With a hint the cells draw their link
    /// needs with their geometry report, one round instead of two; a hint short of the exact
    /// band costs the second round. Results do not depend on it.
    #[serde(default = "default_band_hint")]
    pub band_hint: f64,
    /// Late rebuilds (pipelined time step only): which rebuilds are taken at the end of a
    /// step, their links round running during its force pass.
    #[serde(default)]
    pub late_rebuild: LateRebuild,
    /// How the cells order pair passes and halo exchanges ([`ExchangeStrategy`]). Results do
    /// not depend on it.
    #[serde(default)]
    pub exchange: ExchangeStrategy,
}

fn default_band_hint() -> f64 {
    1.1
}

/// Own pairs, halo pairs and particles counted alike. Not fitted: on the jet no weights make
/// the pair-list count track the compute (BENCHMARKS.md, issue 3, session 17).
pub const DEFAULT_BALANCE_WEIGHTS: [f64; 2] = [1.0, 1.0];

fn default_balance_weights() -> [f64; 2] {
    DEFAULT_BALANCE_WEIGHTS
}

fn default_momentum() -> f64 {
    1.5
}

impl Default for DecompositionConfig {
    fn default() -> Self {
        DecompositionConfig {
            cells: 1,
            threads: 1,
            mode: Mode::Static,
            sigma: 0.0,
            balance_every: 10,
            balance_trigger: 0.0,
            balance_gain: 0.25,
            balance_method: BalanceMethod::Extent,
            balance_load: BalanceLoad::Compute,
            balance_weights: DEFAULT_BALANCE_WEIGHTS,
            balance_momentum: default_momentum(),
            balance_defer: 0,
            checkpoint_every: 0,
            placement: Placement::Grid,
            trace_steps: 200,
            replace: Some(0.05),
            replace_by: ReplaceWeight::Compute,
            tree_fanout: 16,
            band_hint: default_band_hint(),
            late_rebuild: LateRebuild::Off,
            exchange: ExchangeStrategy::InnerFirst,
        }
    }
}

/// The most worker threads a run may ask for (`threads`): each is an OS thread, and a
/// mistyped count (100 000) would otherwise exhaust the process's threads.
pub const MAX_THREADS: usize = 1024;

/// A bad decomposition parameter.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// Unknown mode name.
    #[error("decomposition mode '{0}' is not one of static, flow, balance")]
    BadMode(String),
    /// Zero cells.
    #[error("cells = 0: at least one Voronoi cell is needed")]
    NoCells,
    /// Zero threads.
    #[error("threads = 0: at least one worker thread is needed")]
    NoThreads,
    /// More worker threads than [`MAX_THREADS`].
    #[error("threads = {0}: more than the limit of {MAX_THREADS} worker threads (each is an OS thread)")]
    TooManyThreads(usize),
    /// More cells than particles.
    #[error("cells = {cells} exceeds the number of particles ({particles}): at most one cell per particle")]
    TooManyCells {
        /// Requested cells.
        cells: usize,
        /// Particles in the scene.
        particles: usize,
    },
    /// σ outside [0, 1] or inconsistent with the mode.
    #[error("sigma = {sigma}: {why}")]
    BadSigma {
        /// The value.
        sigma: f64,
        /// Why it is wrong.
        why: &'static str,
    },
    /// balance_every = 0.
    #[error("balance_every = 0: the load must be measured every K ≥ 1 steps")]
    BadBalanceEvery,
    /// κ outside (0, 1].
    #[error("balance_gain = {0}: must be in (0, 1]")]
    BadGain(f64),
    /// β outside [1, 2).
    #[error("balance_momentum = {0}: must be in [1, 2) (1 = first-order diffusion)")]
    BadMomentum(f64),
    /// Crowded fraction outside (0, 1].
    #[error("crowded placement fraction = {0}: must be in (0, 1]")]
    BadFraction(f64),
    /// Wave amplitude outside [0, 1).
    #[error("wave placement amplitude = {0}: must be in [0, 1) (at 1 the cells at the box edge vanish)")]
    BadAmplitude(f64),
    /// Re-placement threshold outside [0, 1).
    #[error("replace = {0}: the fraction by which the heaviest rank must get lighter must be in [0, 1)")]
    BadReplace(f64),
    /// A tree of fan-out 1 (a chain).
    #[error("tree_fanout = 1: the combining tree needs a fan-out of at least 2 (0 = flat)")]
    BadFanout,
    /// A balance trigger that is neither 0 nor above 1.
    #[error("balance_trigger = {0}: the compute max/mean that closes a window early must be above 1 (0 = never)")]
    BadBalanceTrigger(f64),
    /// A negative or non-finite weight of the `pairs` load.
    #[error("balance_weights = {0:?}: the weights of a halo pair and a particle must be finite and >= 0")]
    BadBalanceWeights([f64; 2]),
    /// A band hint margin below 1 (other than 0) or not finite.
    #[error("band_hint = {0}: the margin over the last band must be at least 1 (0 = no hint)")]
    BadBandHint(f64),
}

impl DecompositionConfig {
    /// Checks every parameter against the number of particles.
    pub fn validate(&self, particles: usize) -> Result<(), ConfigError> {
        if self.cells == 0 {
            return Err(ConfigError::NoCells);
        }
        if self.threads == 0 {
            return Err(ConfigError::NoThreads);
        }
        if self.threads > MAX_THREADS {
            return Err(ConfigError::TooManyThreads(self.threads));
        }
        if self.cells > particles {
            return Err(ConfigError::TooManyCells {
                cells: self.cells,
                particles,
            });
        }
        if !(0.0..=1.0).contains(&self.sigma) {
            return Err(ConfigError::BadSigma {
                sigma: self.sigma,
                why: "must be in [0, 1]",
            });
        }
        if self.mode == Mode::Flow && self.sigma != 0.0 {
            return Err(ConfigError::BadSigma {
                sigma: self.sigma,
                why: "flow mode means sigma = 0 (use balance for sigma > 0)",
            });
        }
        if self.balance_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(ConfigError::BadBalanceWeights(self.balance_weights));
        }
        if self.mode == Mode::Balance && self.sigma == 0.0 {
            return Err(ConfigError::BadSigma {
                sigma: self.sigma,
                why: "balance mode needs sigma > 0 (sigma = 0 is flow)",
            });
        }
        if !(self.balance_trigger == 0.0 || (self.balance_trigger > 1.0 && self.balance_trigger.is_finite())) {
            return Err(ConfigError::BadBalanceTrigger(self.balance_trigger));
        }
        if self.balance_every == 0 {
            return Err(ConfigError::BadBalanceEvery);
        }
        if !(self.balance_gain > 0.0 && self.balance_gain <= 1.0) {
            return Err(ConfigError::BadGain(self.balance_gain));
        }
        if !(self.balance_momentum >= 1.0 && self.balance_momentum < 2.0) {
            return Err(ConfigError::BadMomentum(self.balance_momentum));
        }
        if let Placement::Crowded { fraction } = self.placement
            && !(fraction > 0.0 && fraction <= 1.0)
        {
            return Err(ConfigError::BadFraction(fraction));
        }
        if let Placement::Wave { amplitude } = self.placement
            && !(0.0..1.0).contains(&amplitude)
        {
            return Err(ConfigError::BadAmplitude(amplitude));
        }
        if let Some(r) = self.replace
            && !(0.0..1.0).contains(&r)
        {
            return Err(ConfigError::BadReplace(r));
        }
        if self.tree_fanout == 1 {
            return Err(ConfigError::BadFanout);
        }
        if !(self.band_hint == 0.0 || (self.band_hint >= 1.0 && self.band_hint.is_finite())) {
            return Err(ConfigError::BadBandHint(self.band_hint));
        }
        Ok(())
    }
}
