//! The transport interface and its in-process implementation.
//!
//! Endpoints are numbered: cells `0..N`, then the coordinator (`N`) and the writer (`N + 1`).
//! A transport delivers [`Message`]s in order per (sender, receiver) pair; it never looks
//! inside them. [`LocalTransport`] uses unbounded in-process channels (send never blocks, so a
//! compute actor never waits on a slow receiver). [`LocalTransport::with_halo_delay`] is the
//! test transport: every cell-to-cell data message (halo, migration) becomes visible to its
//! receiver only `delay` after it was sent, as if it crossed a slow network.
//! [`EmulatedTransport`] carries messages like [`LocalTransport`] and charges each one a
//! modelled network cost in virtual time ([`crate::emulate`]); the MPI transport
//! (`crate::mpi`, feature `mpi`) uses local channels between endpoints of one rank and MPI
//! between ranks.

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use thiserror::Error;
use tokio::sync::mpsc;

use crate::emulate::Clocks;
use crate::message::Message;

/// A message with its routing data.
#[derive(Debug)]
pub struct Envelope<const D: usize> {
    /// Sending endpoint.
    pub from: usize,
    /// When it was sent.
    pub sent: Instant,
    /// Not to be seen by the receiver before this instant (emulated latency).
    pub deliver_at: Option<Instant>,
    /// The message.
    pub msg: Message<D>,
    /// Virtual time at which it arrives (emulated network only).
    pub arrival_vt: Option<f64>,
}

/// A send that could not be done.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum TransportError {
    /// No such endpoint.
    #[error("no endpoint {to} (there are {n})")]
    NoEndpoint {
        /// Target.
        to: usize,
        /// Endpoints.
        n: usize,
    },
    /// The receiver has gone (it finished or failed).
    #[error("endpoint {to} has stopped receiving ({kind} message from {from} dropped)")]
    Closed {
        /// Target.
        to: usize,
        /// Sender.
        from: usize,
        /// Message kind.
        kind: &'static str,
    },
    /// The message could not be serialised for the network.
    #[error("cannot encode a {kind} message for the network: {why}")]
    Encode {
        /// Message kind.
        kind: &'static str,
        /// Cause.
        why: String,
    },
    /// The network layer has stopped.
    #[error("the network progress thread has stopped ({kind} message to {to} dropped)")]
    NetworkDown {
        /// Target.
        to: usize,
        /// Message kind.
        kind: &'static str,
    },
}

/// Sends messages between endpoints.
pub trait Transport<const D: usize>: Send + Sync + 'static {
    /// The receiving end one endpoint owns.
    type Rx: Receiver<D>;
    /// Sends `msg` from `from` to `to` without blocking.
    fn send(&self, from: usize, to: usize, msg: Message<D>) -> Result<(), TransportError>;
    /// Number of endpoints.
    fn endpoints(&self) -> usize;
    /// The virtual clocks when this transport emulates a network (actors then report virtual
    /// seconds); `None`: wall time.
    fn virtual_clocks(&self) -> Option<Arc<Clocks>> {
        None
    }
    /// Number of ranks the cells are placed on (1 for one process, unemulated).
    fn ranks(&self) -> usize {
        1
    }
    /// The rank endpoint `ep` is placed on now (the coordinator and the writer: 0).
    fn rank_of(&self, _ep: usize) -> usize {
        0
    }
    /// The rank this process is (MPI); 0 otherwise.
    fn local_rank(&self) -> usize {
        0
    }
    /// True when a cell that changes rank must move its actor to another process (MPI); an
    /// emulated move only re-binds the cell's virtual clock.
    fn moves_actors(&self) -> bool {
        false
    }
    /// Places the cells on new ranks, `rank_of[c]` for cell `c`: every later send to a cell
    /// goes to its new rank. Idempotent per `version` (the step it applies to): in a
    /// multi-process run every process applies it once, when the first of its actors learns
    /// of it, and before any of them sends a message of that step.
    fn apply_placement(&self, _version: u64, _rank_of: &[u32]) {}
    /// Sends `msg` to endpoint `to` as placed on `rank` (the coordinator's command to a cell
    /// that is still on its old rank); in one process this is [`Self::send`].
    fn send_to_rank(&self, from: usize, to: usize, _rank: usize, msg: Message<D>) -> Result<(), TransportError> {
        self.send(from, to, msg)
    }
    /// Tells the host of every rank that no more cells will move there (MPI; the end of a
    /// run or an abort); nothing to do in one process.
    fn release_hosts(&self, _from: usize) -> Result<(), TransportError> {
        Ok(())
    }
}

/// The receiving end of one endpoint.
pub trait Receiver<const D: usize>: Send + 'static {
    /// The next message (waits for it; honours emulated latency); `None` when every sender is gone.
    fn recv(&mut self) -> impl Future<Output = Option<Envelope<D>>> + Send;
    /// The same, blocking the calling OS thread (for actors outside the executor, e.g. the writer).
    fn recv_blocking(&mut self) -> Option<Envelope<D>>;
}

/// In-process transport over unbounded channels, optionally delaying halo messages.
pub struct LocalTransport<const D: usize> {
    senders: Vec<mpsc::UnboundedSender<Envelope<D>>>,
    halo_delay: Option<Duration>,
}

/// The receiving end of a [`LocalTransport`] endpoint.
pub struct LocalReceiver<const D: usize> {
    pub(crate) rx: mpsc::UnboundedReceiver<Envelope<D>>,
}

/// `n` unbounded channels: their senders and receivers.
pub(crate) fn channels<const D: usize>(n: usize) -> (Vec<mpsc::UnboundedSender<Envelope<D>>>, Vec<LocalReceiver<D>>) {
    (0..n)
        .map(|_| {
            let (tx, rx) = mpsc::unbounded_channel();
            (tx, LocalReceiver { rx })
        })
        .unzip()
}

impl<const D: usize> LocalTransport<D> {
    /// A transport for `n` endpoints and their receivers.
    pub fn new(n: usize) -> (Arc<Self>, Vec<LocalReceiver<D>>) {
        Self::build(n, None)
    }

    /// The test transport: like [`Self::new`], but every halo or migration message is held back
    /// for `delay` after it is sent.
    pub fn with_halo_delay(n: usize, delay: Duration) -> (Arc<Self>, Vec<LocalReceiver<D>>) {
        Self::build(n, Some(delay))
    }

    fn build(n: usize, halo_delay: Option<Duration>) -> (Arc<Self>, Vec<LocalReceiver<D>>) {
        let (senders, receivers) = channels(n);
        (Arc::new(LocalTransport { senders, halo_delay }), receivers)
    }
}

impl<const D: usize> Transport<D> for LocalTransport<D> {
    type Rx = LocalReceiver<D>;

    fn send(&self, from: usize, to: usize, msg: Message<D>) -> Result<(), TransportError> {
        let n = self.senders.len();
        let tx = self.senders.get(to).ok_or(TransportError::NoEndpoint { to, n })?;
        let sent = Instant::now();
        let deliver_at = match self.halo_delay {
            Some(d) if msg.is_halo() => Some(sent + d),
            _ => None,
        };
        let kind = msg.kind();
        tx.send(Envelope {
            from,
            sent,
            deliver_at,
            msg,
            arrival_vt: None,
        })
        .map_err(|_| TransportError::Closed { to, from, kind })
    }

    fn endpoints(&self) -> usize {
        self.senders.len()
    }
}

impl<const D: usize> Receiver<D> for LocalReceiver<D> {
    async fn recv(&mut self) -> Option<Envelope<D>> {
        let env = self.rx.recv().await?;
        if let Some(at) = env.deliver_at
            && at > Instant::now()
        {
            tokio::time::sleep_until(at.into()).await;
        }
        Some(env)
    }

    fn recv_blocking(&mut self) -> Option<Envelope<D>> {
        let env = self.rx.blocking_recv()?;
        if let Some(at) = env.deliver_at {
            let now = Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            }
        }
        Some(env)
    }
}

/// Counts the bytes bincode would write.
struct SizeCounter(usize);

impl bincode::enc::write::Writer for SizeCounter {
    fn write(&mut self, bytes: &[u8]) -> Result<(), bincode::error::EncodeError> {
        self.0 += bytes.len();
        Ok(())
    }
}

/// Bytes of `msg` on the network (bincode 2, standard configuration, as the MPI transport
/// sends it).
pub fn encoded_len<const D: usize>(msg: &Message<D>) -> Result<usize, TransportError> {
    let mut w = SizeCounter(0);
    bincode::serde::encode_into_writer(msg, &mut w, bincode::config::standard()).map_err(|e| {
        TransportError::Encode {
            kind: msg.kind(),
            why: e.to_string(),
        }
    })?;
    Ok(w.0)
}

/// The emulated-network transport: in-process channels, and every message charged its LogGP
/// cost on the virtual clocks ([`crate::emulate`]).
pub struct EmulatedTransport<const D: usize> {
    senders: Vec<mpsc::UnboundedSender<Envelope<D>>>,
    clocks: Arc<Clocks>,
}

impl<const D: usize> EmulatedTransport<D> {
    /// A transport for `n` endpoints over `clocks`, and the receivers.
    pub fn new(n: usize, clocks: Arc<Clocks>) -> (Arc<Self>, Vec<LocalReceiver<D>>) {
        let (senders, receivers) = channels(n);
        (Arc::new(EmulatedTransport { senders, clocks }), receivers)
    }
}

impl<const D: usize> Transport<D> for EmulatedTransport<D> {
    type Rx = LocalReceiver<D>;

    fn send(&self, from: usize, to: usize, msg: Message<D>) -> Result<(), TransportError> {
        let n = self.senders.len();
        let tx = self.senders.get(to).ok_or(TransportError::NoEndpoint { to, n })?;
        let kind = msg.kind();
        // frames to the writer never delay anyone: do not pay for sizing them
        let bytes = if to + 1 == n { 0 } else { encoded_len(&msg)? };
        let arrival = self.clocks.charge_send(from, to, bytes);
        tx.send(Envelope {
            from,
            sent: Instant::now(),
            deliver_at: None,
            msg,
            arrival_vt: Some(arrival),
        })
        .map_err(|_| TransportError::Closed { to, from, kind })
    }

    fn endpoints(&self) -> usize {
        self.senders.len()
    }

    fn virtual_clocks(&self) -> Option<Arc<Clocks>> {
        Some(self.clocks.clone())
    }

    fn ranks(&self) -> usize {
        self.clocks.ranks()
    }

    fn rank_of(&self, ep: usize) -> usize {
        // the coordinator and the writer (past the cells) are on rank 0
        self.clocks.rank_of(ep)
    }

    fn apply_placement(&self, _version: u64, rank_of: &[u32]) {
        // one process: the coordinator applies it before the step's commands leave
        self.clocks.apply_placement(rank_of);
    }
}
