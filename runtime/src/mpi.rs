//! The MPI transport (feature `mpi`): cells on MPI ranks.
//!
//! Every rank loads the same scene, builds every particle and keeps only the cells placed on
//! it ([`crate::placement`]); the coordinator and the writer live on rank 0. A message to an
//! endpoint of the same rank goes through a local channel, as in [`LocalTransport`]; to
//! another rank it is serialised with bincode 2 (`from`, `to` as two little-endian `u32`,
//! then the [`Message`]) and sent with `MPI_Isend`.
//!
//! **One progress thread per rank owns MPI** (`MPI_THREAD_FUNNELED`: it calls
//! `MPI_Init_thread`, so it is MPI's main thread, and nothing else calls MPI). It takes
//! outgoing messages from a channel and posts `MPI_Isend`s, tests them until they complete,
//! polls `MPI_Improbe` + `MPI_Mrecv` for incoming messages and hands them to the local
//! receivers (unbounded tokio channels: a send there wakes the awaiting actor). When nothing
//! happens it parks on its channel with a timeout that doubles from 2 µs up to
//! `CSPH_MPI_POLL_MAX_US` (default 100 µs): a local send wakes it at once, an incoming message
//! waits at most that long, and an idle rank costs a few percent of one core rather than a
//! spinning core. The CPU time of the progress thread is logged at the end of a run.
//!
//! Collectives: the scene check is an `MPI_Allgather` of a fingerprint; the end of a run is
//! an `MPI_Ibarrier` tested while messages are still drained. The coordinator's reductions
//! and broadcasts travel as its ordinary messages (one vocabulary for every transport).
//!
//! Failure: an error on any rank aborts the actors on every rank through the coordinator
//! (each rank prints its error and exits non-zero after a barrier); a rank that cannot reach
//! that barrier within a timeout, or a rank that dies, ends the job through `MPI_Abort` or
//! `mpirun`'s own clean-up — never a hang.
//!
//! Watchdog: a rank that stops without dying (SIGSTOP, a node that freezes, a process swapped
//! out) would leave the others waiting for its messages forever. The progress threads
//! exchange heartbeats (a one-byte message on a tag of their own, every second: rank 0 to
//! every rank, every rank to rank 0), whatever the actors are doing, so a rank that is slow
//! but alive is never mistaken for a stalled one. When rank 0 has heard nothing from a rank,
//! or a rank nothing from rank 0, for `CSPH_WATCHDOG_S` seconds (default 120; 0 turns the
//! watchdog off), it names the silent rank and ends the job with `MPI_Abort`.
//!
//! Re-placement: when balancing has moved work between ranks (generators move, particles
//! migrate), the coordinator places the cells again ([`crate::placement::replace_cells`]) and
//! a cell whose rank changes **moves**: at the start of the step that applies the new
//! placement it sends its whole state ([`Message::Adopt`]) to the host task of its new rank,
//! which starts its actor there from that state; its receiver and stepper stay behind in a
//! pool for a later return. Every process switches its routing table when the first of its
//! actors receives that step's command, so every message of that step already goes to the
//! new rank, where it waits in the cell's channel until the actor starts. The coordinator
//! sends that command itself to each cell's old rank.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mpi::Threading;
use mpi::point_to_point::{Destination, MatchedReceiveVec, Source};
use mpi::request::{Request, StaticScope};
use mpi::topology::{Communicator, SimpleCommunicator};
use mpi::traits::CommunicatorCollectives;
use tokio::sync::mpsc as tmpsc;

use crate::error::MpiError;
use crate::message::Message;
use crate::transport::{Envelope, LocalReceiver, Transport, TransportError, channels};

const TAG: i32 = 17;
/// The heartbeats' tag.
const BEAT_TAG: i32 = 18;
/// A heartbeat's payload (static: a send may outlive any stack frame).
static BEAT: [u8; 1] = [0];

type Deliver = Box<dyn FnMut(Vec<u8>) -> Result<(), MpiError> + Send>;

enum Req {
    Send {
        rank: usize,
        bytes: Vec<u8>,
    },
    AllGather {
        value: u64,
        reply: mpsc::Sender<Vec<u64>>,
    },
    Attach(Deliver),
    Detach,
    Finish {
        timeout: Duration,
        reply: mpsc::Sender<Result<(), MpiError>>,
    },
    Abort(i32),
    Stop,
}

/// This process's place in the MPI job; the only handle on the progress thread.
pub struct MpiWorld {
    rank: usize,
    size: usize,
    tx: Mutex<mpsc::Sender<Req>>,
    thread: Mutex<Option<JoinHandle<()>>>,
    finished: AtomicBool,
}

impl std::fmt::Debug for MpiWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MpiWorld(rank {} of {})", self.rank, self.size)
    }
}

static WORLD: OnceLock<MpiWorld> = OnceLock::new();

/// True when the process was started by an MPI launcher (`mpirun`, `srun`, ...; see
/// [`crate::launcher`]).
pub fn launched_by_mpi() -> bool {
    crate::launcher::launched()
}

/// Initialises MPI once per process (when started by an MPI launcher) and starts the
/// progress thread; `None` otherwise.
pub fn init_if_launched() -> Result<Option<&'static MpiWorld>, MpiError> {
    if let Some(w) = WORLD.get() {
        return Ok(Some(w));
    }
    if !launched_by_mpi() {
        return Ok(None);
    }
    let (tx, rx) = mpsc::channel();
    let (init_tx, init_rx) = mpsc::channel();
    let thread = std::thread::Builder::new()
        .name("csph-mpi-progress".into())
        .spawn(move || progress(init_tx, rx))
        .map_err(MpiError::Thread)?;
    let (rank, size) = init_rx.recv().map_err(|_| MpiError::InitDied)??;
    let w = MpiWorld {
        rank,
        size,
        tx: Mutex::new(tx),
        thread: Mutex::new(Some(thread)),
        finished: AtomicBool::new(false),
    };
    let _ = WORLD.set(w);
    Ok(WORLD.get())
}

/// The world, when MPI is initialised.
pub fn world() -> Option<&'static MpiWorld> {
    WORLD.get()
}

impl MpiWorld {
    /// This rank.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Number of ranks.
    pub fn size(&self) -> usize {
        self.size
    }

    fn request(&self, r: Req) -> Result<(), MpiError> {
        self.tx
            .lock()
            .map_err(|_| MpiError::Poisoned)?
            .send(r)
            .map_err(|_| MpiError::Stopped)
    }

    fn sender(&self) -> Result<mpsc::Sender<Req>, MpiError> {
        Ok(self.tx.lock().map_err(|_| MpiError::Poisoned)?.clone())
    }

    /// Every rank's `value` (`MPI_Allgather`).
    pub fn all_gather(&self, value: u64) -> Result<Vec<u64>, MpiError> {
        let (reply, rx) = mpsc::channel();
        self.request(Req::AllGather { value, reply })?;
        rx.recv().map_err(|_| MpiError::AllGather)
    }

    /// Checks that every rank has the same `fingerprint` of `what`; the same error on every
    /// rank otherwise.
    pub fn check_same(&self, fingerprint: u64, what: &str) -> Result<(), MpiError> {
        let all = self.all_gather(fingerprint)?;
        let differ: Vec<usize> = (0..all.len()).filter(|&r| all[r] != all[0]).collect();
        if differ.is_empty() {
            return Ok(());
        }
        Err(MpiError::Mismatch {
            what: what.to_string(),
            differ,
            fingerprints: all,
        })
    }

    /// Waits until every send of this rank has completed and every rank got here (an
    /// `MPI_Ibarrier` tested while incoming messages are still drained), at most `timeout`.
    pub fn finish(&self, timeout: Duration) -> Result<(), MpiError> {
        if self.finished.swap(true, Ordering::SeqCst) {
            return Ok(());
        }
        let (reply, rx) = mpsc::channel();
        self.request(Req::Finish { timeout, reply })?;
        rx.recv().map_err(|_| MpiError::BarrierStopped)?
    }

    /// Ends the whole job now (`MPI_Abort`): for a rank that cannot finish with the others.
    pub fn abort(&self, code: i32) -> ! {
        let _ = self.request(Req::Abort(code));
        // the progress thread calls MPI_Abort, which kills this process
        std::thread::sleep(Duration::from_secs(30));
        std::process::exit(code)
    }

    /// Finalises MPI (ends the progress thread); call once at the end of `main`.
    pub fn finalize(&self) {
        let _ = self.request(Req::Stop);
        if let Ok(mut t) = self.thread.lock()
            && let Some(h) = t.take()
        {
            let _ = h.join();
        }
    }

    /// An error on this rank: `message` is printed by the caller; waits (at most `timeout`)
    /// for the other ranks to reach the end too, then finalises; aborts the job if they don't.
    pub fn fail(&self, timeout: Duration) {
        match self.finish(timeout) {
            Ok(()) => self.finalize(),
            Err(e) => {
                eprintln!("rank {}: {e}; aborting the MPI job", self.rank);
                self.abort(1)
            }
        }
    }
}

struct PendingSend {
    req: Request<'static, [u8], StaticScope>,
    buf: *mut [u8],
}

fn progress(init: mpsc::Sender<Result<(usize, usize), MpiError>>, rx: mpsc::Receiver<Req>) {
    let Some((universe, _level)) = mpi::initialize_with_threading(Threading::Funneled) else {
        let _ = init.send(Err(MpiError::Init));
        return;
    };
    let world = universe.world();
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let _ = init.send(Ok((rank, size)));
    let max_poll = std::env::var("CSPH_MPI_POLL_MAX_US")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(100)
        .max(1);
    let mut p = Progress {
        dog: Watchdog::new(rank, size),
        world,
        sends: Vec::new(),
        deliver: None,
        early: Vec::new(),
        detached: false,
        sent: 0,
        received: 0,
    };
    let cpu0 = crate::emulate::thread_cpu_s();
    let wall0 = Instant::now();
    let mut idle = Duration::from_micros(2);
    loop {
        let mut busy = false;
        let first = match rx.recv_timeout(idle) {
            Ok(r) => Some(r),
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => Some(Req::Stop),
        };
        let mut reqs: Vec<Req> = first.into_iter().collect();
        while let Ok(r) = rx.try_recv() {
            reqs.push(r);
        }
        for r in reqs {
            busy = true;
            match r {
                Req::Send { rank, bytes } => p.post(rank, bytes),
                Req::AllGather { value, reply } => {
                    // non-blocking, so that the watchdog still runs if a rank never comes
                    let mut all = vec![0u64; size];
                    let (world, dog) = (&p.world, &mut p.dog);
                    mpi::request::scope(|sc| {
                        let mut req = world.immediate_all_gather_into(sc, &value, &mut all[..]);
                        loop {
                            match req.test() {
                                Ok(_) => break,
                                Err(r) => req = r,
                            }
                            dog.tick(world);
                            std::thread::sleep(Duration::from_micros(20));
                        }
                    });
                    let _ = reply.send(all);
                }
                Req::Attach(d) => {
                    p.deliver = Some(d);
                    p.detached = false;
                    for b in std::mem::take(&mut p.early) {
                        p.hand_over(b);
                    }
                }
                Req::Detach => {
                    p.deliver = None;
                    p.detached = true;
                }
                Req::Finish { timeout, reply } => {
                    let res = p.finish(timeout);
                    let cpu = crate::emulate::thread_cpu_s() - cpu0;
                    let wall = wall0.elapsed().as_secs_f64();
                    tracing::info!(
                        rank,
                        messages_sent = p.sent,
                        messages_received = p.received,
                        progress_cpu_s = cpu,
                        wall_s = wall,
                        "MPI progress thread: {:.1} % of one core",
                        100.0 * cpu / wall.max(1e-9)
                    );
                    let _ = reply.send(res);
                }
                Req::Abort(code) => p.world.abort(code),
                Req::Stop => {
                    // complete what is in flight, then MPI_Finalize (dropping the universe)
                    while !p.sends.is_empty() {
                        p.test_sends();
                        p.poll_incoming();
                    }
                    p.dog.close(&p.world);
                    drop(p);
                    drop(universe);
                    return;
                }
            }
        }
        busy |= p.test_sends();
        busy |= p.poll_incoming();
        p.dog.tick(&p.world);
        idle = if busy {
            Duration::from_micros(2)
        } else {
            (idle * 2).min(Duration::from_micros(max_poll))
        };
    }
}

/// The heartbeats of one rank's progress thread, and the silence it tolerates.
struct Watchdog {
    rank: usize,
    size: usize,
    /// Seconds of silence that end the job (`None`: off).
    limit: Option<Duration>,
    every: Duration,
    last_beat: Option<Instant>,
    /// When each rank was last heard from (rank 0 listens to all; the others to rank 0).
    heard: Vec<Instant>,
    sends: Vec<Request<'static, [u8], StaticScope>>,
    /// False once every rank has reached the end of the run.
    on: bool,
}

impl Watchdog {
    fn new(rank: usize, size: usize) -> Self {
        let limit = match std::env::var("CSPH_WATCHDOG_S").ok().map(|v| v.trim().parse::<f64>()) {
            Some(Ok(0.0)) => None,
            Some(Ok(s)) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
            Some(_) => {
                eprintln!("rank {rank}: CSPH_WATCHDOG_S is not a number of seconds: the watchdog uses 120 s");
                Some(Duration::from_secs(120))
            }
            None => Some(Duration::from_secs(120)),
        };
        let every = limit.map_or(Duration::from_secs(1), |l| (l / 4).min(Duration::from_secs(1)));
        Watchdog {
            rank,
            size,
            limit,
            every,
            last_beat: None,
            heard: vec![Instant::now(); size],
            sends: Vec::new(),
            on: size > 1 && limit.is_some(),
        }
    }

    /// The ranks this one beats to and listens to.
    fn peers(&self) -> std::ops::Range<usize> {
        if self.rank == 0 { 1..self.size } else { 0..1 }
    }

    /// Receives heartbeats, sends this rank's when due, and ends the job when a peer has been
    /// silent too long.
    fn tick(&mut self, world: &SimpleCommunicator) {
        if !self.on {
            return;
        }
        let now = Instant::now();
        while let Some(m) = world.any_process().immediate_matched_probe_with_tag(BEAT_TAG) {
            let (_, status) = m.matched_receive_vec::<u8>();
            if let Some(h) = self.heard.get_mut(status.source_rank() as usize) {
                *h = now;
            }
        }
        self.test_beats();
        if self.last_beat.is_none_or(|t| now.duration_since(t) >= self.every) {
            self.last_beat = Some(now);
            for r in self.peers() {
                let req = world
                    .process_at_rank(r as i32)
                    .immediate_send_with_tag(StaticScope, &BEAT[..], BEAT_TAG);
                self.sends.push(req);
            }
        }
        let Some(limit) = self.limit else { return };
        if let Some(r) = self.peers().find(|&r| now.duration_since(self.heard[r]) > limit) {
            let line = format!(
                "error (rank {} of {}): watchdog: rank {r} has given no sign of life for {:.0} s (its \
                 process is stopped, frozen or cut off): ending the job (CSPH_WATCHDOG_S sets the limit)\n",
                self.rank,
                self.size,
                now.duration_since(self.heard[r]).as_secs_f64()
            );
            {
                use std::io::Write;
                let _ = std::io::stderr().lock().write_all(line.as_bytes());
            }
            world.abort(4);
        }
    }

    fn test_beats(&mut self) {
        let mut keep = Vec::with_capacity(self.sends.len());
        for r in std::mem::take(&mut self.sends) {
            if let Err(r) = r.test() {
                keep.push(r);
            }
        }
        self.sends = keep;
    }

    /// Stops beating at the end of the run: the beats in flight complete (a rank that has
    /// finished does not wait for them) and the silence is no longer watched.
    fn close(&mut self, world: &SimpleCommunicator) {
        self.on = false;
        let deadline = Instant::now() + Duration::from_secs(1);
        while !self.sends.is_empty() && Instant::now() < deadline {
            self.test_beats();
            while let Some(m) = world.any_process().immediate_matched_probe_with_tag(BEAT_TAG) {
                let _ = m.matched_receive_vec::<u8>();
            }
        }
        // a beat that never completed sends from a static buffer: leaving its request is safe
        for r in self.sends.drain(..) {
            std::mem::forget(r);
        }
    }
}

struct Progress {
    dog: Watchdog,
    world: SimpleCommunicator,
    sends: Vec<PendingSend>,
    deliver: Option<Deliver>,
    early: Vec<Vec<u8>>,
    detached: bool,
    sent: u64,
    received: u64,
}

impl Progress {
    fn post(&mut self, rank: usize, bytes: Vec<u8>) {
        let buf: *mut [u8] = Box::into_raw(bytes.into_boxed_slice());
        // SAFETY: the buffer is leaked until the request completes (`test_sends` frees it), so
        // the 'static borrow MPI holds stays valid.
        let data: &'static [u8] = unsafe { &*buf };
        let req = self
            .world
            .process_at_rank(rank as i32)
            .immediate_send_with_tag(StaticScope, data, TAG);
        self.sends.push(PendingSend { req, buf });
        self.sent += 1;
    }

    /// Completes finished sends; true when any did.
    fn test_sends(&mut self) -> bool {
        let mut any = false;
        let mut keep = Vec::with_capacity(self.sends.len());
        for s in std::mem::take(&mut self.sends) {
            match s.req.test() {
                Ok(_) => {
                    // SAFETY: the request is complete; MPI no longer reads the buffer, which
                    // came from Box::into_raw in `post`.
                    drop(unsafe { Box::from_raw(s.buf) });
                    any = true;
                }
                Err(req) => keep.push(PendingSend { req, buf: s.buf }),
            }
        }
        self.sends = keep;
        any
    }

    /// Receives every message that has arrived; true when any did.
    fn poll_incoming(&mut self) -> bool {
        let mut any = false;
        while let Some(m) = self.world.any_process().immediate_matched_probe_with_tag(TAG) {
            let (bytes, _status) = m.matched_receive_vec::<u8>();
            self.received += 1;
            self.hand_over(bytes);
            any = true;
        }
        any
    }

    fn hand_over(&mut self, bytes: Vec<u8>) {
        match self.deliver.as_mut() {
            Some(d) => {
                if let Err(e) = d(bytes) {
                    eprintln!("rank {}: {e}", self.world.rank());
                    self.world.abort(3);
                }
            }
            None if !self.detached => self.early.push(bytes),
            None => {}
        }
    }

    fn finish(&mut self, timeout: Duration) -> Result<(), MpiError> {
        let deadline = Instant::now() + timeout;
        while !self.sends.is_empty() {
            self.test_sends();
            self.poll_incoming();
            self.dog.tick(&self.world);
            if Instant::now() > deadline {
                return Err(MpiError::SendsIncomplete {
                    count: self.sends.len(),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_micros(20));
        }
        let mut barrier = self.world.immediate_barrier();
        loop {
            match barrier.test() {
                Ok(_) => {
                    self.dog.close(&self.world);
                    return Ok(());
                }
                Err(b) => barrier = b,
            }
            self.poll_incoming();
            self.dog.tick(&self.world);
            if Instant::now() > deadline {
                // the request cannot be dropped incomplete; the caller aborts the job
                std::mem::forget(barrier);
                return Err(MpiError::BarrierTimeout {
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
}

/// Local channels for this rank's endpoints, MPI for the others.
///
/// Every rank has a channel for **every** endpoint: a cell that moves here (re-placement)
/// finds the messages its neighbours sent it before its actor started waiting in its own
/// channel. Which rank an endpoint is on is a table of atomics, changed only by
/// [`Transport::apply_placement`] (once per process and step, before any actor of the process
/// sends a message of that step). A message for the **host** of a rank (the endpoint number
/// just past the writer) or an [`Message::Adopt`] goes to this rank's host channel.
pub struct MpiTransport<const D: usize> {
    rank: usize,
    ranks: usize,
    rank_of: Vec<AtomicUsize>,
    placed: Mutex<u64>,
    local: Vec<tmpsc::UnboundedSender<Envelope<D>>>,
    host: tmpsc::UnboundedSender<Envelope<D>>,
    out: mpsc::Sender<Req>,
}

/// What [`MpiTransport::new`] hands to the actors of this rank.
pub struct MpiEndpoints<const D: usize> {
    /// The receiver of every endpoint (those of other ranks wait for cells that move here).
    pub receivers: Vec<LocalReceiver<D>>,
    /// This rank's host: adoptions of cells that move here, and the end of the moves.
    pub host: LocalReceiver<D>,
}

fn envelope<const D: usize>(from: usize, msg: Message<D>) -> Envelope<D> {
    Envelope {
        from,
        sent: Instant::now(),
        deliver_at: None,
        msg,
        arrival_vt: None,
    }
}

impl<const D: usize> MpiTransport<D> {
    /// A transport over `world` for endpoints placed by `rank_of` (cells, coordinator, writer)
    /// and the receivers of every endpoint. Incoming messages that arrived before this call
    /// are delivered now.
    pub fn new(world: &MpiWorld, rank_of: Vec<usize>) -> Result<(Arc<Self>, MpiEndpoints<D>), MpiError> {
        let n = rank_of.len();
        let (local, receivers) = channels::<D>(n);
        let (host_tx, host_rx) = channels::<D>(1);
        let host = host_tx[0].clone();
        let me = world.rank();
        let deliver_to = local.clone();
        let deliver_host = host.clone();
        let deliver: Deliver = Box::new(move |bytes: Vec<u8>| {
            if bytes.len() < 8 {
                return Err(MpiError::ShortMessage(bytes.len()));
            }
            let from = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize;
            let to = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize;
            let (msg, _): (Message<D>, usize) =
                bincode::serde::decode_from_slice(&bytes[8..], bincode::config::standard()).map_err(|e| {
                    MpiError::Decode {
                        from,
                        to,
                        why: e.to_string(),
                    }
                })?;
            let tx = if to == n || matches!(msg, Message::Adopt(_)) {
                &deliver_host
            } else {
                deliver_to.get(to).ok_or(MpiError::NoEndpoint { to, n })?
            };
            // a receiver that has finished (after an abort) drops late messages
            let _ = tx.send(envelope(from, msg));
            Ok(())
        });
        world.request(Req::Attach(deliver))?;
        let host_rx = host_rx.into_iter().next().ok_or(MpiError::NoHostChannel)?;
        Ok((
            Arc::new(MpiTransport {
                rank: me,
                ranks: world.size(),
                rank_of: rank_of.into_iter().map(AtomicUsize::new).collect(),
                placed: Mutex::new(0),
                local,
                host,
                out: world.sender()?,
            }),
            MpiEndpoints {
                receivers,
                host: host_rx,
            },
        ))
    }

    /// Stops handing incoming messages to this transport's receivers.
    pub fn detach(world: &MpiWorld) {
        let _ = world.request(Req::Detach);
    }

    fn post(&self, from: usize, to: usize, rank: usize, msg: Message<D>) -> Result<(), TransportError> {
        let kind = msg.kind();
        let bytes = crate::transport::encode_for_network(from, to, &msg)?;
        self.out
            .send(Req::Send { rank, bytes })
            .map_err(|_| TransportError::NetworkDown { to, kind })
    }
}

impl<const D: usize> Transport<D> for MpiTransport<D> {
    type Rx = LocalReceiver<D>;

    fn send(&self, from: usize, to: usize, msg: Message<D>) -> Result<(), TransportError> {
        let n = self.rank_of.len();
        let rank = self
            .rank_of
            .get(to)
            .ok_or(TransportError::NoEndpoint { to, n })?
            .load(Ordering::Relaxed);
        self.send_to_rank(from, to, rank, msg)
    }

    fn endpoints(&self) -> usize {
        self.rank_of.len()
    }

    fn ranks(&self) -> usize {
        self.ranks
    }

    fn rank_of(&self, ep: usize) -> usize {
        self.rank_of.get(ep).map(|r| r.load(Ordering::Relaxed)).unwrap_or(0)
    }

    fn local_rank(&self) -> usize {
        self.rank
    }

    fn moves_actors(&self) -> bool {
        true
    }

    fn apply_placement(&self, version: u64, rank_of: &[u32]) {
        // the lock orders this process's actors: whoever comes second sees the new table
        let Ok(mut placed) = self.placed.lock() else {
            return;
        };
        if version <= *placed {
            return;
        }
        for (a, &r) in self.rank_of.iter().zip(rank_of) {
            if (r as usize) < self.ranks {
                a.store(r as usize, Ordering::Relaxed);
            }
        }
        *placed = version;
    }

    fn send_to_rank(&self, from: usize, to: usize, rank: usize, msg: Message<D>) -> Result<(), TransportError> {
        let n = self.rank_of.len();
        if rank != self.rank {
            return self.post(from, to, rank, msg);
        }
        let kind = msg.kind();
        let tx = if to == n || matches!(msg, Message::Adopt(_)) {
            &self.host
        } else {
            self.local.get(to).ok_or(TransportError::NoEndpoint { to, n })?
        };
        tx.send(envelope(from, msg))
            .map_err(|_| TransportError::Closed { to, from, kind })
    }

    fn release_hosts(&self, from: usize) -> Result<(), TransportError> {
        let host = self.rank_of.len();
        for r in 0..self.ranks {
            self.send_to_rank(from, host, r, Message::Done)?;
        }
        Ok(())
    }
}
