//! The writer actor and the runtime's own files: merged frames, checkpoints (atomic), the
//! Chrome trace and the load table.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use csph_physics::boundary::Domain;
use serde::{Deserialize, Serialize};

pub use crate::checkpoint::{Checkpoint, CheckpointDriver};
use crate::config::DecompositionConfig;
use crate::error::WriterError;
use crate::message::{CoordinatorState, Frame, FramePurpose, Message, ParticleBatch, TraceEvent};
use crate::report::LoadRow;
use crate::transport::Receiver;

/// Every cell's particles at one instant, wrapped into the box and ordered by id.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergedFrame<const D: usize> {
    /// Time.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Particles, ordered by id, positions wrapped into the box.
    pub particles: ParticleBatch<D>,
    /// Owning cell of each particle.
    pub cell: Vec<u32>,
}

/// A sink's own error (whatever type its writers use); the writer names the snapshot or probe
/// it failed on ([`WriterError`]).
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// Receives snapshots on the writer thread (never on a compute actor).
pub trait OutputSink<const D: usize>: Send + 'static {
    /// Snapshot number `index`.
    fn snapshot(&mut self, index: usize, frame: &MergedFrame<D>) -> Result<(), SinkError>;
    /// A new record `[t, values…]` of probe `probe` ([`crate::probe`]).
    fn probe_row(&mut self, _probe: usize, _row: &[f64]) -> Result<(), SinkError> {
        Ok(())
    }
    /// The writer stops (the run ended, or failed: what was recorded so far is kept).
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

/// A sink that drops everything (tests, benchmarks).
pub struct NoOutput;

impl<const D: usize> OutputSink<D> for NoOutput {
    fn snapshot(&mut self, _: usize, _: &MergedFrame<D>) -> Result<(), SinkError> {
        Ok(())
    }
}

/// A failed [`write_atomic`]: what was being done, to which file, and the operating system's
/// error. The cause is part of the message and not also chained as a `source` (an error chain
/// printed with `{:#}` would otherwise say it twice).
#[derive(Debug, thiserror::Error)]
#[error("{action} '{}': {cause}", path.display())]
pub struct WriteError {
    /// What was being done: "creating", "writing", "flushing", "syncing", "renaming into".
    pub action: &'static str,
    /// The file concerned (the temporary `NAME.tmp` until the rename).
    pub path: PathBuf,
    /// The underlying error.
    pub cause: std::io::Error,
}

/// Writes `bytes` to `path` atomically; see [`write_atomic_with`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes a file atomically, streaming: `fill` writes the content into a buffered writer on
/// `NAME.tmp` in the same folder, which is then flushed, `sync_all`ed and renamed over `NAME`,
/// and the folder is synced so that the rename itself is durable (POSIX; where the folder
/// cannot be opened that last step is skipped, the content being synced already). A crash or
/// a full disk leaves the previous `NAME` intact; a failed write removes its temporary file.
/// Two writers must not target the same `NAME` at the same time (they would share
/// `NAME.tmp`).
pub fn write_atomic_with<F>(path: &Path, fill: F) -> Result<(), WriteError>
where
    F: FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
{
    let fail = |action: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |cause: std::io::Error| WriteError { action, path, cause }
    };
    let Some(name) = path.file_name() else {
        return Err(fail("naming a temporary file for", path)(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the path does not name a file",
        )));
    };
    let mut tmp_name = name.to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let result = (|| -> Result<(), WriteError> {
        let file = std::fs::File::create(&tmp).map_err(fail("creating", &tmp))?;
        let mut writer = std::io::BufWriter::with_capacity(1 << 16, file);
        fill(&mut writer).map_err(fail("writing", &tmp))?;
        let file = writer
            .into_inner()
            .map_err(|e| fail("flushing", &tmp)(e.into_error()))?;
        file.sync_all().map_err(fail("syncing", &tmp))?;
        drop(file);
        std::fs::rename(&tmp, path).map_err(fail("renaming into", path))
    })();
    match result {
        Ok(()) => {
            #[cfg(unix)]
            {
                let parent = match path.parent() {
                    Some(p) if !p.as_os_str().is_empty() => p,
                    _ => Path::new("."),
                };
                if let Ok(dir) = std::fs::File::open(parent) {
                    let _ = dir.sync_all();
                }
            }
            Ok(())
        }
        Err(e) => {
            // best effort: creating it may be what failed
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// The timeline as Chrome trace-event JSON (opens in Perfetto): pid = rank (0), tid = cell.
pub fn trace_json(traces: &[Vec<TraceEvent>]) -> String {
    let mut ev = Vec::new();
    for (c, t) in traces.iter().enumerate() {
        ev.push(serde_json::json!({"name": "thread_name", "ph": "M", "pid": 0, "tid": c, "args": {"name": format!("cell {c}")}}));
        for e in t {
            ev.push(serde_json::json!({
                "name": e.name, "cat": e.cat, "ph": "X", "pid": 0, "tid": c,
                "ts": e.ts_us, "dur": e.dur_us, "args": {"step": e.step}
            }));
        }
    }
    serde_json::json!({"traceEvents": ev, "displayTimeUnit": "ms"}).to_string()
}

/// A CSV record writer over `w`, the one every table of this code goes through (the runtime's and the binary's): `,`
/// between fields, `\n` after each record, a field quoted only where it holds `,`, `"`, CR or
/// LF (`QuoteStyle::Necessary`, so numbers and plain names are written as they are). Numbers
/// are formatted by the callers (here `{:e}`); a record of another width than the first is an
/// error.
pub fn record_writer<W: std::io::Write>(w: W) -> ::csv::Writer<W> {
    ::csv::WriterBuilder::new()
        .has_headers(false)
        .quote_style(::csv::QuoteStyle::Necessary)
        .terminator(::csv::Terminator::Any(b'\n'))
        .from_writer(w)
}

/// The CSV text of `records` (the header first), through [`record_writer`].
pub fn csv_text<R, F>(records: impl IntoIterator<Item = R>) -> String
where
    R: IntoIterator<Item = F>,
    F: AsRef<str>,
{
    let mut w = record_writer(Vec::new());
    for record in records {
        // writing into memory fails only on a record of the wrong width, a caller's bug
        if let Err(e) = w.write_record(record.into_iter().map(|f| f.as_ref().as_bytes().to_vec())) {
            panic!("CSV record: {e}");
        }
    }
    let bytes = w
        .into_inner()
        .unwrap_or_else(|e| panic!("CSV into memory: {}", e.error()));
    // every field was a str
    String::from_utf8(bytes).unwrap_or_else(|e| panic!("CSV text: {e}"))
}

/// `load.csv`: one row per balancing step: step, time, imbalance (max/mean load), the compute
/// share ([`LoadRow::compute_share`]: Σ compute / (cores · step time) over the window), the
/// bound load balance alone puts on it ([`LoadRow::balance_bound`]), rank imbalance (max/mean
/// compute of the ranks), cells moved to another rank, then the load of every cell.
pub fn load_csv(rows: &[LoadRow]) -> String {
    let n = rows.first().map(|r| r.load.len()).unwrap_or(0);
    let mut header: Vec<String> = [
        "step",
        "time",
        "imbalance",
        "compute_share",
        "balance_bound",
        "rank_imbalance",
        "moved",
        "hidden_fraction",
        "exposed_wait_s",
        "inner_fraction",
    ]
    .map(String::from)
    .to_vec();
    header.extend((0..n).map(|c| format!("L_{c}")));
    // each cell's hidden-communication fraction over the window
    header.extend((0..n).map(|c| format!("H_{c}")));
    let records = rows.iter().map(|r| {
        let mut f = vec![
            r.step.to_string(),
            format!("{:e}", r.time),
            format!("{:.6}", r.imbalance),
            format!("{:.6}", r.compute_share),
            format!("{:.6}", r.balance_bound),
            format!("{:.6}", r.rank_imbalance),
            r.moved.to_string(),
        ];
        // the window's overlap books over every cell
        let o = r
            .overlap
            .iter()
            .fold(crate::report::OverlapBooks::default(), |a, b| a.add(b));
        f.push(format!("{:.6}", o.hidden_fraction()));
        f.push(format!("{:e}", o.exposed_wait_s));
        f.push(format!("{:.6}", o.inner_fraction()));
        f.extend(r.load.iter().map(|l| format!("{l:.6}")));
        f.extend((0..n).map(|c| {
            let h = r.overlap.get(c).map(|o| o.hidden_fraction()).unwrap_or(0.0);
            format!("{h:.6}")
        }));
        f
    });
    csv_text(std::iter::once(header).chain(records))
}

/// `work.csv`: one row per balancing step and cell, with the cell's sums over the window:
/// compute and exchange seconds, own pairs, halo pairs, its particles (the mean count over the
/// window's steps) and particle-steps (the sum).
/// What a cost model of the pair passes is fitted to (BENCHMARKS.md, issue 3, session 17).
pub fn work_csv(rows: &[LoadRow]) -> String {
    let header = [
        "step",
        "cell",
        "compute_s",
        "exchange_s",
        "own_pairs",
        "halo_pairs",
        "particles",
        "particle_steps",
        "comm_s",
        "hidden_s",
        "exposed_wait_s",
        "inner_s",
        "boundary_s",
    ]
    .map(String::from);
    let records = rows.iter().flat_map(|r| {
        r.work.iter().enumerate().map(move |(c, w)| {
            let ex = r.exchange_s.get(c).copied().unwrap_or(0.0);
            let cs = r.compute_s.get(c).copied().unwrap_or(0.0);
            let o = r.overlap.get(c).copied().unwrap_or_default();
            [
                r.step.to_string(),
                c.to_string(),
                format!("{cs:e}"),
                format!("{ex:e}"),
                w[0].to_string(),
                w[1].to_string(),
                if r.steps > 0 {
                    format!("{:.0}", w[2] / r.steps as f64)
                } else {
                    w[2].to_string()
                },
                w[2].to_string(),
                format!("{:e}", o.comm_s),
                format!("{:e}", o.hidden_s),
                format!("{:e}", o.exposed_wait_s),
                format!("{:e}", o.inner_s),
                format!("{:e}", o.boundary_s),
            ]
        })
    });
    csv_text(std::iter::once(header).chain(records))
}

/// Merges cell frames (in cell order) into one frame ordered by id.
pub fn merge<const D: usize>(frames: Vec<Frame<D>>, domain: &Domain<D>) -> MergedFrame<D> {
    let time = frames.first().map(|f| f.time).unwrap_or(0.0);
    let step = frames.first().map(|f| f.step).unwrap_or(0);
    let mut all = ParticleBatch::<D>::default();
    let mut cell = Vec::new();
    for (c, f) in frames.iter().enumerate() {
        all.extend(&f.particles);
        cell.extend(std::iter::repeat_n(c as u32, f.particles.len()));
    }
    for x in all.x.iter_mut() {
        domain.wrap(x);
    }
    let mut order: Vec<usize> = (0..all.len()).collect();
    order.sort_by_key(|&i| all.id[i]);
    let mut sorted = ParticleBatch::<D>::default();
    let mut sorted_cell = Vec::with_capacity(order.len());
    for &i in &order {
        sorted.id.push(all.id[i]);
        sorted.material.push(all.material[i]);
        sorted.x.push(all.x[i]);
        sorted.v.push(all.v[i]);
        sorted.m.push(all.m[i]);
        sorted.rho.push(all.rho[i]);
        sorted.e.push(all.e[i]);
        sorted.h.push(all.h[i]);
        sorted.p.push(all.p[i]);
        sorted.c.push(all.c[i]);
        sorted.dvdt.push(all.dvdt[i]);
        sorted.drhodt.push(all.drhodt[i]);
        sorted.dedt.push(all.dedt[i]);
        sorted.vsig.push(all.vsig[i]);
        if let Some(&k) = all.density_scale.get(i) {
            sorted.density_scale.push(k);
        }
        if let Some(sf) = all.solid.as_ref() {
            sorted
                .solid
                .get_or_insert_with(csph_physics::store::SolidFields::default)
                .push_copy(sf, i);
        }
        sorted_cell.push(cell[i]);
    }
    MergedFrame {
        time,
        step,
        particles: sorted,
        cell: sorted_cell,
    }
}

/// What the writer hands back at the end.
pub(crate) struct WriterOutcome<const D: usize> {
    pub final_frame: Option<MergedFrame<D>>,
    pub traces: Vec<Vec<TraceEvent>>,
    pub rebuilds: Vec<u64>,
    pub error: Option<WriterError>,
}

/// The writer actor (an OS thread): assembles frames, calls the sink, writes checkpoints.
#[allow(clippy::too_many_arguments)]
pub(crate) fn writer_loop<const D: usize, R: Receiver<D>>(
    n: usize,
    mut rx: R,
    mut sink: Box<dyn OutputSink<D>>,
    checkpoint_path: Option<PathBuf>,
    config: DecompositionConfig,
    domain: Domain<D>,
    scene: u64,
    stop: Option<crate::stop::StopRule>,
) -> WriterOutcome<D> {
    let mut frames: HashMap<(FramePurpose, u64), Vec<Option<Frame<D>>>> = HashMap::new();
    let mut metas: HashMap<u64, CoordinatorState<D>> = HashMap::new();
    let mut traces: Vec<Option<Vec<TraceEvent>>> = vec![None; n];
    let mut out = WriterOutcome {
        final_frame: None,
        traces: Vec::new(),
        rebuilds: vec![0; n],
        error: None,
    };
    let mut done = false;
    let note = |out: &mut WriterOutcome<D>, e: WriterError| {
        if out.error.is_none() {
            out.error = Some(e);
        }
    };
    while let Some(env) = rx.recv_blocking() {
        match env.msg {
            Message::Frame(f) if env.from < n => {
                let key = (f.purpose, f.step);
                let slot = frames.entry(key).or_insert_with(|| (0..n).map(|_| None).collect());
                slot[env.from] = Some(*f);
                if slot.iter().all(|s| s.is_some()) {
                    let all: Vec<Frame<D>> = frames.remove(&key).into_iter().flatten().flatten().collect();
                    match key.0 {
                        FramePurpose::Snapshot(k) => {
                            let m = merge(all, &domain);
                            if let Err(e) = sink.snapshot(k, &m) {
                                note(
                                    &mut out,
                                    WriterError::Snapshot {
                                        index: k,
                                        why: e.to_string(),
                                    },
                                );
                            }
                        }
                        FramePurpose::Final => {
                            out.rebuilds = all.iter().map(|f| f.rebuilds).collect();
                            out.final_frame = Some(merge(all, &domain));
                        }
                        FramePurpose::Checkpoint => {
                            // put the frames back until the coordinator's state arrives
                            frames.insert(key, all.into_iter().map(Some).collect());
                        }
                    }
                }
            }
            Message::CheckpointMeta(st) => {
                metas.insert(st.step, *st);
            }
            Message::ProbeRows(rows) => {
                for (k, row) in rows {
                    if let Err(e) = sink.probe_row(k as usize, &row) {
                        note(
                            &mut out,
                            WriterError::Probe {
                                probe: k,
                                why: e.to_string(),
                            },
                        );
                    }
                }
            }
            // a cell that moved between ranks sends its timeline in parts
            Message::Trace(t) if env.from < n => traces[env.from].get_or_insert_with(Vec::new).extend(t),
            Message::Done => done = true,
            Message::Abort(why) => {
                note(&mut out, WriterError::Aborted(why));
                break;
            }
            _ => {}
        }
        // complete checkpoints
        let ready: Vec<u64> = metas
            .keys()
            .copied()
            .filter(|s| {
                frames
                    .get(&(FramePurpose::Checkpoint, *s))
                    .is_some_and(|v| v.iter().all(|f| f.is_some()))
            })
            .collect();
        for s in ready {
            let (Some(state), Some(fr)) = (metas.remove(&s), frames.remove(&(FramePurpose::Checkpoint, s))) else {
                continue;
            };
            let fr: Vec<Frame<D>> = fr.into_iter().flatten().collect();
            let rebuilds: Vec<u64> = fr.iter().map(|f| f.rebuilds).collect();
            let (cells, lists) = fr.into_iter().map(|f| (f.particles, f.lists.map(|l| *l))).unzip();
            let ck = Checkpoint {
                version: crate::PROTOCOL_VERSION,
                scene,
                driver: CheckpointDriver::Runtime,
                config: config.clone(),
                state,
                rebuilds,
                lists,
                cells,
                stepper: None,
            };
            if let Some(p) = &checkpoint_path {
                let t0 = std::time::Instant::now();
                match ck.write(p) {
                    Ok(()) => {
                        if let Some(rule) = &stop {
                            rule.record_checkpoint(t0.elapsed().as_secs_f64());
                        }
                    }
                    Err(e) => note(&mut out, WriterError::Checkpoint(e)),
                }
            }
        }
        if done && out.final_frame.is_some() && traces.iter().all(|t| t.is_some()) {
            break;
        }
    }
    if let Err(e) = sink.finish() {
        note(&mut out, WriterError::Finish(e.to_string()));
    }
    out.traces = traces.into_iter().map(|t| t.unwrap_or_default()).collect();
    out
}
