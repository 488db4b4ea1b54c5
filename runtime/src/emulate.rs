//! Many-rank emulation on one node: a LogGP network model and one virtual clock per emulated
//! rank.
//!
//! `csph run SCENE --emulate-ranks P --network MODEL` places the cells on `P` emulated ranks
//! (by generator position, [`crate::placement`]) and runs them all in this process. Every
//! actor keeps a **virtual clock** (seconds):
//!
//! * a compute or exchange phase advances it by the **CPU time** the phase used on its worker
//!   thread (`CLOCK_THREAD_CPUTIME_ID`, not wall time: the executor's threads share the
//!   node's cores, an emulated rank has one of its own). Cells of one rank share that rank's
//!   core: a phase goes into the earliest gap of the core's busy intervals that starts no
//!   earlier than the cell's clock (first fit, so a cell that the executor happens to run
//!   late in real time still fills the virtual idle time before it); the time spent waiting
//!   for the core is booked as wait;
//! * a message carries the virtual time at which it arrives; waiting for a message moves the
//!   receiver's clock to `max(clock, arrival)` and books the gap as wait.
//!
//! Message costs follow LogGP (Alexandrov, Ionescu, Schauser, Scheiman, SPAA 1995): for a
//! message of `k` bytes sent at virtual time `t` by a rank whose network interface is free at
//! `t_nic`, transmission starts at `s = max(t, t_nic)`, the sender is busy `o` (its clock
//! becomes `s + o`), the interface is free again at `s + g + (k − 1) G`, and the message
//! arrives at `s + o + (k − 1) G + L + o`. Above the eager limit a rendezvous handshake adds a
//! round trip `2 (L + o)`. Messages between cells of one rank cost nothing (local channels).
//! Collectives are real messages: commands, reports and the rebuild rounds travel the
//! coordinator's combining tree ([`crate::tree`]), each hop a point-to-point message charged
//! as above (the coordinator sits on rank 0), and every actor's clock advances by the CPU
//! time of its own merging and sending. Messages to the writer cost the sender `o` and never
//! delay anyone.
//!
//! **Serialisation** ([`NetworkModel::encode`], on for every network but `ideal`; `encode=0`
//! turns it off): the MPI transport encodes every message to another rank with bincode on
//! the sending actor's thread and decodes it on the receiving rank's progress thread. The
//! emulator does the same work — it encodes the message with the same configuration and
//! header, decodes it and delivers the decoded copy — and charges the measured thread CPU
//! time: the encoding to the sender's clock (on its rank's core, before the message leaves),
//! the decoding to the receiving rank's core ([`Clocks::charge_decode`]: the message is
//! handed over `decode` after its arrival, and the core time is taken from the rank's cells,
//! as a progress thread on a rank's only core takes it). Messages within a rank cost
//! nothing, not even the CPU time of sizing them. `progress=F` gives each rank's progress
//! thread a share `F` of its core: every phase on the core takes `1 / (1 − F)` of its CPU
//! time (default 0: the progress thread has a spare core).
//!
//! The cells report virtual compute / wait / exchange seconds instead of wall seconds, so the
//! coordinator's load `L = t_compute / t_total` and the balancer see the emulated machine.
//! The coordinator records per step and per rank the virtual compute, wait and exchange
//! ([`EmulationReport`]). Approximations: first fit is not an exact replay of a scheduler
//! (a phase booked early in real time can hold a gap a virtually earlier phase would have
//! taken; cells do not preempt each other, as in tokio, but the progress thread's decoding
//! preempts a cell's phase — stretching it by the decoding's length — when it was booked
//! first, and otherwise waits for the next gap, as a phase cannot be stretched after it was
//! booked); the coordinator has no
//! core of its own to share (its encoding advances its own clock); a cell that moves to
//! another rank pays the LogGP cost of its state, not its serialisation; the progress
//! thread's polling is the constant share `progress`, not modelled per message.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, RwLock};

use serde::{Deserialize, Serialize};

/// LogGP parameters of an interconnect (seconds, seconds per byte, bytes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetworkModel {
    /// Name (preset or `custom`).
    pub name: String,
    /// Latency `L`, s.
    pub latency_s: f64,
    /// Per-message CPU overhead `o` (each side), s.
    pub overhead_s: f64,
    /// Gap `g` between consecutive messages of one rank, s.
    pub gap_s: f64,
    /// Gap per byte `G` (inverse bandwidth), s/byte.
    pub gap_per_byte_s: f64,
    /// Messages above this many bytes use the rendezvous protocol.
    pub eager_limit: usize,
    /// Charge the serialisation of every message between ranks as the MPI transport pays it
    /// (bincode encoding on the sender, decoding on the receiving rank's core, both measured);
    /// off: the model of sessions 1–5 (only the LogGP cost). On for every network but `ideal`.
    #[serde(default = "yes")]
    pub encode: bool,
    /// Fraction of each rank's core taken by its MPI progress thread (polling, posting):
    /// every phase on the core takes `1 / (1 − F)` of its CPU time. 0 (a spare core for the
    /// progress thread, the default) … < 1.
    #[serde(default)]
    pub progress_share: f64,
}

fn yes() -> bool {
    true
}

/// A bad `--network` value.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("--network '{spec}': {why}")]
pub struct NetworkError {
    /// The value given.
    pub spec: String,
    /// What is wrong.
    pub why: String,
}

impl NetworkModel {
    /// Preset names, with one line each.
    pub const PRESETS: [(&'static str, &'static str); 5] = [
        (
            "ib-hdr",
            "InfiniBand HDR 200 Gb/s: L 1.0 µs, o 0.2 µs, g 0.1 µs, 24 GB/s, eager 16 KiB",
        ),
        (
            "ib-edr",
            "InfiniBand EDR 100 Gb/s: L 1.2 µs, o 0.3 µs, g 0.15 µs, 12 GB/s, eager 16 KiB",
        ),
        (
            "ethernet-10g",
            "10 Gb Ethernet, TCP: L 15 µs, o 3 µs, g 2 µs, 1.15 GB/s, eager 64 KiB",
        ),
        (
            "shm",
            "one node, shared memory (OpenMPI vader; ping-pong on the development box): L 0.15 µs, o 0.3 µs, g 0.1 µs, 2 GB/s, eager 4 KiB",
        ),
        ("ideal", "no cost at all (compute only; no serialisation charged)"),
    ];

    /// A preset by name (see [`Self::PRESETS`]).
    pub fn preset(name: &str) -> Option<Self> {
        let m = |l: f64, o: f64, g: f64, gbs: f64, eager: usize| NetworkModel {
            name: name.to_string(),
            latency_s: l * 1e-6,
            overhead_s: o * 1e-6,
            gap_s: g * 1e-6,
            gap_per_byte_s: if gbs > 0.0 { 1.0 / (gbs * 1e9) } else { 0.0 },
            eager_limit: eager,
            encode: name != "ideal",
            progress_share: 0.0,
        };
        Some(match name {
            "ib-hdr" => m(1.0, 0.2, 0.1, 24.0, 16 << 10),
            "ib-edr" => m(1.2, 0.3, 0.15, 12.0, 16 << 10),
            "ethernet-10g" => m(15.0, 3.0, 2.0, 1.15, 64 << 10),
            "shm" => m(0.15, 0.3, 0.1, 2.0, 4 << 10),
            "ideal" => m(0.0, 0.0, 0.0, 0.0, usize::MAX),
            _ => return None,
        })
    }

    /// Parses `PRESET`, `PRESET,key=value,...` or `custom,key=value,...` with keys `L`, `o`,
    /// `g` (µs), `bw` (GB/s), `eager` (bytes), `encode` (0 or 1: charge serialisation) and
    /// `progress` (the progress thread's share of a core, 0 … < 1); `custom` starts from
    /// zero LogGP cost, with serialisation charged.
    pub fn parse(spec: &str) -> Result<Self, NetworkError> {
        let err = |why: String| NetworkError {
            spec: spec.to_string(),
            why,
        };
        let mut parts = spec.split(',').map(str::trim);
        let head = parts.next().unwrap_or("");
        let mut model = if head == "custom" {
            let mut m = Self::preset("ideal").ok_or_else(|| err("no ideal preset".into()))?;
            m.name = "custom".into();
            m.eager_limit = 16 << 10;
            m.encode = true;
            m
        } else {
            Self::preset(head).ok_or_else(|| {
                let names: Vec<&str> = Self::PRESETS.iter().map(|p| p.0).collect();
                err(format!(
                    "'{head}' is not a preset ({}) nor custom,L=..,o=..,g=..,bw=..,eager=..",
                    names.join(", ")
                ))
            })?
        };
        let mut changed = false;
        for kv in parts {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| err(format!("'{kv}' is not key=value")))?;
            let x: f64 = v.trim().parse().map_err(|_| err(format!("'{v}' is not a number")))?;
            if !(x.is_finite() && x >= 0.0) {
                return Err(err(format!("{k} = {v} must be finite and ≥ 0")));
            }
            match k.trim() {
                "L" => model.latency_s = x * 1e-6,
                "o" => model.overhead_s = x * 1e-6,
                "g" => model.gap_s = x * 1e-6,
                "bw" => model.gap_per_byte_s = if x > 0.0 { 1.0 / (x * 1e9) } else { 0.0 },
                "eager" => model.eager_limit = x as usize,
                "encode" if x == 0.0 || x == 1.0 => model.encode = x == 1.0,
                "encode" => return Err(err(format!("encode = {v} must be 0 or 1"))),
                "progress" if x < 1.0 => model.progress_share = x,
                "progress" => return Err(err(format!("progress = {v} must be < 1 (a share of a core)"))),
                other => {
                    return Err(err(format!(
                        "unknown key '{other}' (L, o, g in µs; bw in GB/s; eager in bytes; encode 0/1; progress 0..1)"
                    )));
                }
            }
            changed = true;
        }
        if changed && head != "custom" {
            model.name = format!("{head} (modified)");
        }
        Ok(model)
    }

    /// Seconds a `bytes`-byte message spends on one hop after leaving the sender's interface
    /// (`o + (k − 1) G + L + o`, plus a rendezvous round trip above the eager limit).
    pub fn hop_s(&self, bytes: usize) -> f64 {
        let k = bytes.max(1) as f64;
        let mut t = 2.0 * self.overhead_s + (k - 1.0) * self.gap_per_byte_s + self.latency_s;
        if bytes > self.eager_limit {
            t += 2.0 * (self.latency_s + self.overhead_s);
        }
        t
    }
}

/// What to emulate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Emulation {
    /// Number of emulated ranks (≤ cells).
    pub ranks: usize,
    /// The network between them.
    pub network: NetworkModel,
}

/// Virtual seconds of one emulated rank in one step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RankStep {
    /// Σ compute seconds of the rank's cells.
    pub compute_s: f64,
    /// Σ wait seconds (messages and the rank's core).
    pub wait_s: f64,
    /// Σ exchange seconds (packing, unpacking, send overheads).
    pub exchange_s: f64,
}

/// One step of the emulated machine.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EmulatedStep {
    /// Step.
    pub step: u64,
    /// Virtual seconds from the previous step's last report to this one's (the predicted
    /// time of this step on the emulated machine).
    pub time_s: f64,
    /// Whether it rebuilt.
    pub rebuild: bool,
    /// Per rank.
    pub ranks: Vec<RankStep>,
    /// CPU seconds of the coordinator's own work since the last step's record (deciding the
    /// step, drawing a rebuild's links, gathering the reports; its messages' encoding is
    /// charged apart, as exchange).
    #[serde(default)]
    pub coordinator_s: f64,
}

/// What an emulated run reports.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EmulationReport {
    /// Emulated ranks.
    pub ranks: usize,
    /// Cells.
    pub cells: usize,
    /// Network model.
    pub network: Option<NetworkModel>,
    /// Rank of every cell (at the end, after any re-placement).
    pub rank_of: Vec<usize>,
    /// Cells moved to another rank by re-placements (a cell moved twice counts twice).
    #[serde(default)]
    pub moves: usize,
    /// Bytes of cell state moved between ranks by re-placements.
    #[serde(default)]
    pub moved_bytes: u64,
    /// Every step.
    pub steps: Vec<EmulatedStep>,
    /// Σ halo particles received / Σ own particles, at the first rebuild.
    pub halo_fraction_start: f64,
    /// The same at the last rebuild.
    pub halo_fraction_end: f64,
}

impl EmulationReport {
    /// Mean predicted seconds per step over steps `from..` (step 0, the initial pass, is
    /// skipped).
    pub fn time_per_step(&self, from: usize) -> f64 {
        let s: Vec<f64> = self
            .steps
            .iter()
            .filter(|s| s.step > 0)
            .skip(from)
            .map(|s| s.time_s)
            .collect();
        if s.is_empty() {
            0.0
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        }
    }

    /// Parallel efficiency over steps in `range` (by position among steps > 0):
    /// `Σ compute / (P · Σ step time)`.
    pub fn efficiency(&self, range: std::ops::Range<usize>) -> f64 {
        let steps: Vec<&EmulatedStep> = self.steps.iter().filter(|s| s.step > 0).collect();
        let sel = &steps[range.start.min(steps.len())..range.end.min(steps.len())];
        let compute: f64 = sel.iter().flat_map(|s| &s.ranks).map(|r| r.compute_s).sum();
        let time: f64 = sel.iter().map(|s| s.time_s).sum();
        if time > 0.0 {
            compute / (self.ranks as f64 * time)
        } else {
            0.0
        }
    }

    /// Compute, wait and exchange shares of the ranks' time over steps in `range`: Σ compute
    /// / (P · Σ step time), Σ exchange / (P · Σ step time), and wait the rest (a rank's time
    /// is the step time; the waits of cells that share a rank overlap their neighbours' work).
    pub fn shares(&self, range: std::ops::Range<usize>) -> (f64, f64, f64) {
        let steps: Vec<&EmulatedStep> = self.steps.iter().filter(|s| s.step > 0).collect();
        let sel = &steps[range.start.min(steps.len())..range.end.min(steps.len())];
        let (mut c, mut x) = (0.0, 0.0);
        for r in sel.iter().flat_map(|s| &s.ranks) {
            c += r.compute_s;
            x += r.exchange_s;
        }
        let t: f64 = sel.iter().map(|s| s.time_s).sum::<f64>() * self.ranks as f64;
        if t <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let (c, x) = (c / t, x / t);
        (c, (1.0 - c - x).max(0.0), x)
    }

    /// `ranks.csv`: step, rank, virtual compute / wait / exchange seconds, step time.
    pub fn ranks_csv(&self) -> String {
        let header = [
            "step",
            "rank",
            "compute_s",
            "wait_s",
            "exchange_s",
            "step_time_s",
            "rebuild",
        ]
        .map(String::from);
        let records = self.steps.iter().flat_map(|st| {
            st.ranks.iter().enumerate().map(move |(r, rs)| {
                [
                    st.step.to_string(),
                    r.to_string(),
                    format!("{:e}", rs.compute_s),
                    format!("{:e}", rs.wait_s),
                    format!("{:e}", rs.exchange_s),
                    format!("{:e}", st.time_s),
                    (st.rebuild as u8).to_string(),
                ]
            })
        });
        crate::output::csv_text(std::iter::once(header).chain(records))
    }
}

/// An `f64` in an atomic.
#[derive(Default)]
struct AtomicF64(AtomicU64);

impl AtomicF64 {
    fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
    fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }
    fn add(&self, d: f64) {
        let _ = self.0.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |b| {
            Some((f64::from_bits(b) + d).to_bits())
        });
    }
    fn take(&self) -> f64 {
        f64::from_bits(self.0.swap(0, Ordering::Relaxed))
    }
}

#[derive(Default)]
struct RankState {
    /// Busy intervals of the rank's core, sorted, not overlapping: `(begin, end, preempts)`,
    /// `preempts` for the progress thread's decoding (it preempts a cell's phase), not for
    /// the cells' own phases (actors on one worker thread run to their next `.await`).
    busy: Vec<(f64, f64, bool)>,
    nic_free: f64,
}

impl RankState {
    /// A cell's phase of `d` seconds of core time, ready at `t`: it starts at the first
    /// `s ≥ t` outside every other cell's phase, and decodings (the progress thread) that
    /// fall inside it preempt it, so it ends `d` plus their length after `s`. Books the
    /// pieces it runs in; returns its end.
    fn place(&mut self, t: f64, d: f64) -> f64 {
        let mut s = t;
        'start: loop {
            let (mut cur, mut left) = (s, d);
            let mut pieces = Vec::new();
            for &(b, e, preempts) in &self.busy {
                if e <= cur {
                    continue;
                }
                if b >= cur + left {
                    break;
                }
                if !preempts {
                    // another cell's phase holds the core: start after it
                    s = e;
                    continue 'start;
                }
                if b > cur {
                    pieces.push((cur, b));
                    left -= b - cur;
                }
                cur = e;
            }
            if left > 0.0 {
                pieces.push((cur, cur + left));
            }
            for (b, e) in pieces {
                self.insert(b, e, false);
            }
            return cur + left;
        }
    }

    /// The progress thread's decoding of `d` seconds, from `t`: the first gap of that length
    /// (a cell's phase booked before it cannot be stretched after the fact); returns its start.
    fn place_decode(&mut self, t: f64, d: f64) -> f64 {
        let mut s = t;
        for &(b, e, _) in &self.busy {
            if s + d <= b {
                break;
            }
            if e > s {
                s = e;
            }
        }
        if d > 0.0 {
            self.insert(s, s + d, true);
        }
        s
    }

    fn insert(&mut self, b: f64, e: f64, preempts: bool) {
        if e > b {
            let at = self.busy.partition_point(|&(x, _, _)| x < b);
            self.busy.insert(at, (b, e, preempts));
        }
    }
}

/// The virtual clocks of an emulated run: one per endpoint (cells, coordinator, writer) and
/// the core and network interface of every emulated rank.
pub struct Clocks {
    model: NetworkModel,
    n_cells: usize,
    rank_of: Vec<AtomicUsize>,
    ranks: usize,
    vt: Vec<AtomicF64>,
    rank_state: Vec<Mutex<RankState>>,
    cells_of: RwLock<Vec<Vec<usize>>>,
    halo_n: Vec<AtomicUsize>,
    own_n: Vec<AtomicUsize>,
    halo_start: Mutex<Option<f64>>,
    report: Mutex<EmulationReport>,
    /// Per endpoint: thread CPU seconds its actor spent inside the transport on work the
    /// transport charges itself (or that the real transport does not do); not charged again.
    cpu_excluded: Vec<AtomicF64>,
    /// Per endpoint: seconds waited for the core by work charged from the transport.
    core_wait: Vec<AtomicF64>,
    /// Per endpoint: the CPU seconds its actor's own work was charged so far (the
    /// coordinator's is reported per step).
    cpu_used: Vec<AtomicF64>,
    /// The coordinator's `cpu_used` at the last recorded step.
    coordinator_mark: AtomicF64,
}

impl Clocks {
    /// Clocks for `rank_of.len()` cells on `ranks` ranks (the coordinator and the writer sit
    /// on rank 0).
    pub fn new(model: NetworkModel, rank_of: Vec<usize>, ranks: usize) -> Self {
        let n = rank_of.len();
        let mut cells_of = vec![Vec::new(); ranks];
        for (c, &r) in rank_of.iter().enumerate() {
            if let Some(v) = cells_of.get_mut(r) {
                v.push(c);
            }
        }
        Clocks {
            cells_of: RwLock::new(cells_of),
            n_cells: n,
            ranks,
            vt: (0..n + 2).map(|_| AtomicF64::default()).collect(),
            rank_state: (0..ranks).map(|_| Mutex::new(RankState::default())).collect(),
            halo_n: (0..n).map(|_| AtomicUsize::new(0)).collect(),
            own_n: (0..n).map(|_| AtomicUsize::new(0)).collect(),
            halo_start: Mutex::new(None),
            cpu_excluded: (0..n + 2).map(|_| AtomicF64::default()).collect(),
            core_wait: (0..n + 2).map(|_| AtomicF64::default()).collect(),
            cpu_used: (0..n + 2).map(|_| AtomicF64::default()).collect(),
            coordinator_mark: AtomicF64::default(),
            report: Mutex::new(EmulationReport {
                ranks,
                cells: n,
                network: Some(model.clone()),
                rank_of: rank_of.clone(),
                ..Default::default()
            }),
            rank_of: rank_of.into_iter().map(AtomicUsize::new).collect(),
            model,
        }
    }

    fn rank(&self, ep: usize) -> usize {
        self.rank_of.get(ep).map(|r| r.load(Ordering::Relaxed)).unwrap_or(0)
    }

    /// Number of emulated ranks.
    pub fn ranks(&self) -> usize {
        self.ranks
    }

    /// The rank of cell `cell` now.
    pub fn rank_of(&self, cell: usize) -> usize {
        self.rank(cell)
    }

    /// Places the cells on new ranks (the coordinator calls this between steps, while no
    /// cell computes); each moved cell then pays for its move with [`Self::charge_move`].
    pub fn apply_placement(&self, rank_of: &[u32]) {
        let mut cells_of = vec![Vec::new(); self.ranks];
        let mut moved = 0;
        for (c, a) in self.rank_of.iter().enumerate() {
            let r = rank_of.get(c).map(|&r| r as usize).filter(|&r| r < self.ranks);
            if let Some(r) = r {
                moved += usize::from(a.swap(r, Ordering::Relaxed) != r);
            }
            cells_of[a.load(Ordering::Relaxed)].push(c);
        }
        if let Ok(mut w) = self.cells_of.write() {
            *w = cells_of;
        }
        if let Ok(mut rep) = self.report.lock() {
            rep.rank_of = self.rank_of.iter().map(|a| a.load(Ordering::Relaxed)).collect();
            rep.moves += moved;
        }
    }

    /// Cell `cell` moved from rank `from` to its new rank with `bytes` bytes of state: its
    /// clock goes to the arrival of that message (sent through `from`'s network interface,
    /// as a point-to-point message); returns the virtual seconds the move took.
    pub fn charge_move(&self, cell: usize, from: usize, bytes: usize) -> f64 {
        let t = self.now(cell);
        let m = &self.model;
        let start = match self.rank_state.get(from).and_then(|r| r.lock().ok()) {
            Some(mut r) => {
                let s = t.max(r.nic_free);
                r.nic_free = s + m.gap_s + (bytes.max(1) - 1) as f64 * m.gap_per_byte_s;
                s
            }
            None => t,
        };
        let arrival = start + m.hop_s(bytes);
        self.set(cell, arrival);
        if let Ok(mut rep) = self.report.lock() {
            rep.moved_bytes += bytes as u64;
        }
        arrival - t
    }

    /// The virtual time of endpoint `ep`.
    pub fn now(&self, ep: usize) -> f64 {
        self.vt.get(ep).map(|v| v.get()).unwrap_or(0.0)
    }

    fn set(&self, ep: usize, t: f64) {
        if let Some(v) = self.vt.get(ep) {
            v.set(t);
        }
    }

    /// Charges a message of `bytes` bytes sent now by `from` to `to`; returns its virtual
    /// arrival time.
    pub fn charge_send(&self, from: usize, to: usize, bytes: usize) -> f64 {
        let writer = self.n_cells + 1;
        let t = self.now(from);
        let m = &self.model;
        if to == writer {
            if from < self.n_cells && self.rank(from) != 0 {
                self.set(from, t + m.overhead_s);
            }
            return t;
        }
        let (rf, rt) = (self.rank(from), self.rank(to));
        if rf == rt {
            return t;
        }
        let start = match self.rank_state.get(rf).and_then(|r| r.lock().ok()) {
            Some(mut r) => {
                let s = t.max(r.nic_free);
                r.nic_free = s + m.gap_s + (bytes.max(1) - 1) as f64 * m.gap_per_byte_s;
                s
            }
            None => t,
        };
        self.set(from, start + m.overhead_s);
        start + m.hop_s(bytes)
    }

    /// The earliest clock of the cells on `rank` (no cell of it will ask for the core
    /// before); `None` when no cell is there.
    fn core_horizon(&self, rank: usize) -> Option<f64> {
        match self.cells_of.read() {
            Ok(cells_of) => match cells_of.get(rank) {
                Some(cells) if !cells.is_empty() => {
                    Some(cells.iter().map(|&c| self.now(c)).fold(f64::INFINITY, f64::min))
                }
                _ => None,
            },
            Err(_) => None,
        }
    }

    /// Seconds `cpu_s` of work take on a rank's core that its progress thread shares.
    fn on_shared_core(&self, cpu_s: f64) -> f64 {
        let f = self.model.progress_share;
        if f > 0.0 && f < 1.0 { cpu_s / (1.0 - f) } else { cpu_s }
    }

    /// Runs `cpu_s` seconds of work of cell `ep` on its rank's core; returns the seconds the
    /// cell waited for the core.
    fn run_on_core(&self, ep: usize, cpu_s: f64) -> f64 {
        let t = self.now(ep);
        if ep >= self.n_cells {
            self.set(ep, t + cpu_s);
            return 0.0;
        }
        let cpu_s = self.on_shared_core(cpu_s);
        let rank = self.rank(ep);
        // a rank with one cell books its core too: decoding (`charge_decode`) can hold it
        let horizon = self.core_horizon(rank);
        let end = match self.rank_state.get(rank).and_then(|r| r.lock().ok()) {
            Some(mut r) => {
                if let Some(horizon) = horizon {
                    r.busy.retain(|&(_, e, _)| e > horizon);
                    r.place(t, cpu_s)
                } else {
                    t + cpu_s
                }
            }
            None => t + cpu_s,
        };
        self.set(ep, end);
        (end - t - cpu_s).max(0.0)
    }

    /// Whether serialisation is charged at all ([`NetworkModel::encode`]).
    pub fn encodes(&self) -> bool {
        self.model.encode
    }

    /// Whether a message from `from` to `to` crosses ranks (the coordinator and the writer
    /// are on rank 0) and its serialisation is charged ([`NetworkModel::encode`]).
    pub fn charges_serialisation(&self, from: usize, to: usize) -> bool {
        self.model.encode && self.rank(from) != self.rank(to)
    }

    /// `cpu_s` thread CPU seconds that endpoint `ep`'s actor spent in the transport are not
    /// to be charged to it by its next `ActorClock::charge` (the transport charged them
    /// itself, or the real transport does not do that work).
    pub fn exclude_cpu(&self, ep: usize, cpu_s: f64) {
        if let Some(a) = self.cpu_excluded.get(ep) {
            a.add(cpu_s.max(0.0));
        }
    }

    /// The sender `from` encoded a message to another rank in `cpu_s` seconds (as the MPI
    /// transport does on the sending actor's thread): they run on its rank's core, before
    /// the message leaves ([`Self::charge_send`] next).
    pub fn charge_encode(&self, from: usize, cpu_s: f64) {
        let w = self.run_on_core(from, cpu_s);
        if let Some(a) = self.core_wait.get(from) {
            a.add(w);
        }
    }

    /// A message to `to` that arrives at `at` takes `cpu_s` seconds to decode on the
    /// progress thread of `to`'s rank; returns when it is handed over to `to`. The progress
    /// thread wakes for it and preempts the rank's cells, so it is handed over at `at +
    /// cpu_s`; the core time it takes is theirs (each rank has one core): it is booked on the
    /// rank's core in the first gap from `max(at, earliest clock of the rank's cells)` on
    /// (the core before the earliest clock is spent), and a cell's phase booked later across
    /// it is preempted: it runs around the decoding and ends that much later. (Session 6
    /// deferred the whole phase until after the decoding instead, so a 30 ms force loop
    /// across a 20 µs decoding started after it: tens of ms of phantom wait per step on a
    /// rank that receives many messages, e.g. the coordinator's.)
    pub fn charge_decode(&self, to: usize, at: f64, cpu_s: f64) -> f64 {
        let d = self.on_shared_core(cpu_s);
        let rank = self.rank(to);
        if let Some(horizon) = self.core_horizon(rank)
            && let Some(mut r) = self.rank_state.get(rank).and_then(|r| r.lock().ok())
        {
            r.busy.retain(|&(_, e, _)| e > horizon);
            r.place_decode(at.max(horizon), d);
        }
        at + d
    }

    /// Records cell `cell`'s own and halo particle counts after a rebuild.
    pub fn note_halo(&self, cell: usize, own: usize, halo: usize) {
        if let (Some(h), Some(o)) = (self.halo_n.get(cell), self.own_n.get(cell)) {
            h.store(halo, Ordering::Relaxed);
            o.store(own, Ordering::Relaxed);
        }
    }

    fn halo_fraction(&self) -> f64 {
        let h: usize = self.halo_n.iter().map(|a| a.load(Ordering::Relaxed)).sum();
        let o: usize = self.own_n.iter().map(|a| a.load(Ordering::Relaxed)).sum();
        h as f64 / (o.max(1)) as f64
    }

    /// The coordinator's record of one step: per-cell virtual (compute, wait, exchange).
    pub(crate) fn record_step(&self, step: u64, time_s: f64, rebuild: bool, cells: &[(f64, f64, f64)]) {
        let mut ranks = vec![RankStep::default(); self.ranks];
        for (c, &(cp, w, x)) in cells.iter().enumerate() {
            if let Some(r) = ranks.get_mut(self.rank(c)) {
                r.compute_s += cp;
                r.wait_s += w;
                r.exchange_s += x;
            }
        }
        let frac = self.halo_fraction();
        if let Ok(mut h) = self.halo_start.lock()
            && h.is_none()
            && frac > 0.0
        {
            *h = Some(frac);
        }
        let co = self.cpu_used.get(self.n_cells).map_or(0.0, AtomicF64::get);
        let coordinator_s = co - self.coordinator_mark.get();
        self.coordinator_mark.set(co);
        if let Ok(mut rep) = self.report.lock() {
            rep.steps.push(EmulatedStep {
                step,
                time_s,
                rebuild,
                ranks,
                coordinator_s,
            });
            rep.halo_fraction_end = frac;
        }
    }

    /// Continues the record of an interrupted run (its report at its last checkpoint): the
    /// steps, moves and the first rebuild's halo fraction carry over when it ran on as many
    /// ranks; on another rank count the record starts afresh.
    pub fn continue_from(&self, before: &EmulationReport) {
        if before.ranks != self.ranks {
            return;
        }
        if let Ok(mut rep) = self.report.lock() {
            let mut steps = before.steps.clone();
            steps.append(&mut rep.steps);
            rep.steps = steps;
            rep.moves += before.moves;
            rep.moved_bytes += before.moved_bytes;
            if rep.halo_fraction_end == 0.0 {
                rep.halo_fraction_end = before.halo_fraction_end;
            }
        }
        if let Ok(mut h) = self.halo_start.lock()
            && before.halo_fraction_start > 0.0
        {
            *h = Some(before.halo_fraction_start);
        }
    }

    /// Everything recorded.
    pub fn report(&self) -> EmulationReport {
        let mut r = self.report.lock().map(|r| r.clone()).unwrap_or_default();
        r.halo_fraction_start = self.halo_start.lock().ok().and_then(|h| *h).unwrap_or(0.0);
        r
    }
}

/// CPU seconds the calling thread has used.
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_THREAD_CPUTIME_ID is
    // supported on every Linux and BSD.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// One actor's handle on its virtual clock.
pub(crate) struct ActorClock {
    clocks: std::sync::Arc<Clocks>,
    ep: usize,
    cpu_mark: f64,
    core_wait: f64,
}

impl ActorClock {
    pub fn new(clocks: std::sync::Arc<Clocks>, ep: usize) -> Self {
        ActorClock {
            clocks,
            ep,
            cpu_mark: thread_cpu_s(),
            core_wait: 0.0,
        }
    }

    pub fn clocks(&self) -> &Clocks {
        &self.clocks
    }

    /// The actor's virtual time.
    pub fn now(&self) -> f64 {
        self.clocks.now(self.ep)
    }

    /// After an `.await` (the task may continue on another thread): restart the CPU count
    /// (what the transport excluded since the last mark is dropped with it).
    pub fn resume(&mut self) {
        self.cpu_mark = thread_cpu_s();
        if let Some(a) = self.clocks.cpu_excluded.get(self.ep) {
            a.take();
        }
    }

    /// Moves the clock on by the CPU time used since the last mark (less what the transport
    /// charged itself, [`Clocks::exclude_cpu`]).
    pub fn charge(&mut self) {
        let now = thread_cpu_s();
        let excluded = self
            .clocks
            .cpu_excluded
            .get(self.ep)
            .map(AtomicF64::take)
            .unwrap_or(0.0);
        let d = (now - self.cpu_mark - excluded).max(0.0);
        self.cpu_mark = now;
        if let Some(u) = self.clocks.cpu_used.get(self.ep) {
            u.add(d);
        }
        self.core_wait += self.clocks.run_on_core(self.ep, d);
    }

    /// Seconds waited for the core since the last call.
    pub fn take_core_wait(&mut self) -> f64 {
        let from_transport = self.clocks.core_wait.get(self.ep).map(AtomicF64::take).unwrap_or(0.0);
        std::mem::take(&mut self.core_wait) + from_transport
    }

    /// A message that arrives at virtual time `at` has been taken.
    pub fn arrive(&mut self, at: f64) {
        if at > self.now() {
            self.clocks.set(self.ep, at);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_custom_overrides() {
        let m = NetworkModel::parse("ib-hdr").unwrap();
        assert_eq!(m.latency_s, 1e-6);
        assert!((1.0 / m.gap_per_byte_s - 24e9).abs() < 1.0);
        let c = NetworkModel::parse("custom,L=2,o=0.5,g=0.25,bw=10,eager=100").unwrap();
        assert!((c.latency_s - 2e-6).abs() + (c.overhead_s - 0.5e-6).abs() + (c.gap_s - 0.25e-6).abs() < 1e-18);
        assert_eq!(c.eager_limit, 100);
        let e = NetworkModel::parse("ib-edr,L=5").unwrap();
        assert!((e.latency_s - 5e-6).abs() < 1e-18);
        assert!(e.name.contains("modified"));
        assert!(NetworkModel::parse("myrinet").is_err());
        assert!(NetworkModel::parse("custom,L").is_err());
        assert!(NetworkModel::parse("custom,L=-1").is_err());
        assert!(NetworkModel::parse("custom,x=1").is_err());
    }

    #[test]
    fn loggp_costs() {
        let m = NetworkModel::parse("custom,L=1,o=0.5,g=2,bw=1,eager=1000").unwrap();
        // eager: o + (k-1) G + L + o
        let k = 501;
        let want = 0.5e-6 + 500.0 * 1e-9 + 1e-6 + 0.5e-6;
        assert!((m.hop_s(k) - want).abs() < 1e-15);
        // rendezvous adds a round trip
        let big = 2001;
        let want_big = 0.5e-6 + 2000.0 * 1e-9 + 1e-6 + 0.5e-6 + 2.0 * (1e-6 + 0.5e-6);
        assert!((m.hop_s(big) - want_big).abs() < 1e-15);
        // two cells on two ranks: sender busy o, the second message waits for the gap
        let clocks = Clocks::new(m.clone(), vec![0, 1, 1], 2);
        let a1 = clocks.charge_send(0, 1, k);
        assert!((a1 - want).abs() < 1e-15);
        assert!((clocks.now(0) - 0.5e-6).abs() < 1e-15);
        let a2 = clocks.charge_send(0, 2, k);
        let start2 = 2e-6 + 500.0 * 1e-9; // g + (k-1) G after the first start
        assert!((a2 - (start2 + want)).abs() < 1e-15, "{a2} vs {}", start2 + want);
        // same rank: free
        let t = clocks.now(1);
        assert_eq!(clocks.charge_send(1, 2, 10_000), t);
        // to the coordinator (on rank 0): a point-to-point message
        let t0 = clocks.now(1);
        let a = clocks.charge_send(1, 3, 100);
        assert!((a - (t0 + m.hop_s(100))).abs() < 1e-15);
    }

    #[test]
    fn cells_of_one_rank_share_its_core() {
        let m = NetworkModel::preset("ideal").unwrap();
        let clocks = Clocks::new(m, vec![0, 0, 1], 2);
        clocks.set(0, 2.0);
        assert_eq!(clocks.run_on_core(0, 1.0), 0.0); // busy [2, 3]
        // cell 1 (same rank, clock 0) fits before cell 0's interval
        assert_eq!(clocks.run_on_core(1, 1.5), 0.0); // busy [0, 1.5]
        assert_eq!(clocks.now(1), 1.5);
        // the next second of cell 1 does not fit in [1.5, 2]: it waits for [2, 3] to end
        assert_eq!(clocks.run_on_core(1, 1.0), 1.5);
        assert_eq!(clocks.now(1), 4.0);
        // cell 2 has a core of its own
        assert_eq!(clocks.run_on_core(2, 1.0), 0.0);
        assert_eq!(clocks.now(2), 1.0);
    }

    #[test]
    fn serialisation_switch_and_progress_share_parse() {
        assert!(NetworkModel::parse("shm").unwrap().encode);
        assert!(NetworkModel::parse("custom,L=1").unwrap().encode);
        assert!(!NetworkModel::parse("ideal").unwrap().encode);
        assert!(NetworkModel::parse("ideal,encode=1").unwrap().encode);
        let m = NetworkModel::parse("shm,encode=0,progress=0.2").unwrap();
        assert!(!m.encode);
        assert_eq!(m.progress_share, 0.2);
        assert!(NetworkModel::parse("shm,encode=2").is_err());
        assert!(NetworkModel::parse("shm,progress=1").is_err());
        // a report written before the switch existed reads as serialisation on
        let old =
            r#"{"name":"shm","latency_s":0.0,"overhead_s":0.0,"gap_s":0.0,"gap_per_byte_s":0.0,"eager_limit":4096}"#;
        let m: NetworkModel = serde_json::from_str(old).unwrap();
        assert!(m.encode && m.progress_share == 0.0);
    }

    #[test]
    fn decoding_preempts_the_phases_of_a_one_cell_rank() {
        let m = NetworkModel::preset("shm").unwrap();
        let clocks = Clocks::new(m, vec![0, 1], 2);
        // a message to cell 1 arrives at 1 s and takes 0.5 s to decode: handed over at 1.5 s
        assert_eq!(clocks.charge_decode(1, 1.0, 0.5), 1.5);
        // 1.2 s of cell 1's work (from 0) are preempted by the decoding (the progress thread
        // takes the core from 1 to 1.5 s): they end at 1.7 s, 0.5 s later than on a free core
        assert!((clocks.run_on_core(1, 1.2) - 0.5).abs() < 1e-12);
        assert!((clocks.now(1) - 1.7).abs() < 1e-12);
        // a second decoding that arrives inside cell 1's next phase preempts it too, but not
        // another cell's phase: cell 0 (rank 0) is untouched
        assert_eq!(clocks.charge_decode(1, 2.0, 0.25), 2.25);
        assert!((clocks.run_on_core(1, 1.0) - 0.25).abs() < 1e-12);
        assert!((clocks.now(1) - 2.95).abs() < 1e-12);
        // rank 0 is untouched
        assert_eq!(clocks.run_on_core(0, 1.0), 0.0);
        assert_eq!(clocks.now(0), 1.0);
    }

    #[test]
    fn the_progress_share_stretches_a_rank_s_work() {
        let m = NetworkModel::parse("ideal,progress=0.2").unwrap();
        let clocks = Clocks::new(m, vec![0], 1);
        clocks.run_on_core(0, 0.8);
        assert!((clocks.now(0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn cpu_the_transport_charged_is_not_charged_again() {
        let m = NetworkModel::preset("ideal").unwrap();
        let clocks = std::sync::Arc::new(Clocks::new(m, vec![0], 1));
        let mut c = ActorClock::new(clocks.clone(), 0);
        clocks.exclude_cpu(0, 10.0);
        c.charge();
        assert_eq!(clocks.now(0), 0.0);
        // an exclusion before an `.await` goes with the CPU time the resume drops
        clocks.exclude_cpu(0, 10.0);
        c.resume();
        let t0 = thread_cpu_s();
        while thread_cpu_s() - t0 < 1e-3 {}
        c.charge();
        assert!(clocks.now(0) >= 1e-3);
    }
}
