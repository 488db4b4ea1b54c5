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

/// A message between ranks as the MPI transport sends it: `from`, `to` as two little-endian
/// `u32`, then the message in bincode 2 (standard configuration).
///
/// The buffer is sized first (a cheap pass: a column is one length), so the encoding writes
/// into it without growing it (growing by doubling copied about as many bytes again as a
/// halo message holds).
pub fn encode_for_network<const D: usize>(from: usize, to: usize, msg: &Message<D>) -> Result<Vec<u8>, TransportError> {
    let mut bytes = Vec::with_capacity(8 + encoded_len(msg)?);
    bytes.extend_from_slice(&(from as u32).to_le_bytes());
    bytes.extend_from_slice(&(to as u32).to_le_bytes());
    bincode::serde::encode_into_std_write(msg, &mut bytes, bincode::config::standard()).map_err(|e| {
        TransportError::Encode {
            kind: msg.kind(),
            why: e.to_string(),
        }
    })?;
    Ok(bytes)
}

/// The message in `bytes` from [`encode_for_network`] (its header skipped).
pub fn decode_from_network<const D: usize>(bytes: &[u8]) -> Result<Message<D>, TransportError> {
    let body = bytes.get(8..).unwrap_or(&[]);
    bincode::serde::decode_from_slice(body, bincode::config::standard())
        .map(|(m, _)| m)
        .map_err(|e| TransportError::Encode {
            kind: "received",
            why: format!("cannot decode it again: {e}"),
        })
}

/// What serialising one message between ranks cost: the message as decoded, its bytes on
/// the network (with the 8-byte header) and the seconds of encoding (with dropping the
/// original, as the MPI sender does) and of decoding (with freeing the buffer).
pub struct Serialised<const D: usize> {
    /// The decoded copy (what the receiver gets, as over MPI).
    pub msg: Message<D>,
    /// Bytes sent.
    pub bytes: usize,
    /// Encoding CPU seconds (sender).
    pub encode_s: f64,
    /// Decoding CPU seconds (receiver's progress thread).
    pub decode_s: f64,
}

/// Encodes `msg` as the MPI transport does and decodes it again, timing both on the
/// monotonic clock. A message takes microseconds to serialise, so the thread being preempted
/// within one is rare; the thread CPU clock would cost a system call of about 1 µs per
/// reading (measured on these machines: 1.0 µs against 27 ns), as much as encoding a small
/// message, and three readings per message were a visible part of the emulated exchange.
pub fn serialise_round_trip<const D: usize>(
    from: usize,
    to: usize,
    msg: Message<D>,
) -> Result<Serialised<D>, TransportError> {
    let t0 = Instant::now();
    let bytes = encode_for_network(from, to, &msg)?;
    drop(msg);
    let t1 = Instant::now();
    let msg = decode_from_network(&bytes)?;
    let n = bytes.len();
    // the receiver frees the buffer after decoding it (the progress thread does)
    drop(bytes);
    let t2 = Instant::now();
    Ok(Serialised {
        msg,
        bytes: n,
        encode_s: (t1 - t0).as_secs_f64(),
        decode_s: (t2 - t1).as_secs_f64(),
    })
}

/// The emulated-network transport: in-process channels, and every message charged its LogGP
/// cost on the virtual clocks ([`crate::emulate`]). With [`crate::emulate::NetworkModel::encode`]
/// (the default but for `ideal`) a message between ranks is really encoded and decoded as
/// by the MPI transport: the encoding's CPU time is charged to the sender before the message
/// leaves, the decoding's to the receiving rank's core ([`Clocks::charge_decode`]); the
/// receiver gets the decoded copy. Messages within a rank cost nothing, not even the sizing
/// the emulator needs for the coordinator's collectives.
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

impl<const D: usize> EmulatedTransport<D> {
    /// The message (decoded again if it crosses ranks) and its virtual arrival, with
    /// serialisation charged: between ranks the measured encoding on the sender and decoding
    /// on the receiving rank; within a rank nothing (the CPU time of sizing a message for the
    /// coordinator's collective cost is not the sender's).
    fn charge_serialised(&self, from: usize, to: usize, msg: Message<D>) -> Result<(Message<D>, f64), TransportError> {
        // the sender's thread spends this call on the emulator's books and on serialising,
        // which is charged explicitly below: excluded from its next charge (timed on the
        // monotonic clock, as `serialise_round_trip` is)
        let t0 = Instant::now();
        let coordinator = self.senders.len().saturating_sub(2);
        let out = if self.clocks.charges_serialisation(from, to) {
            let s = serialise_round_trip(from, to, msg)?;
            self.clocks.charge_encode(from, s.encode_s);
            let arrival = self.clocks.charge_send(from, to, s.bytes);
            (s.msg, self.clocks.charge_decode(to, arrival, s.decode_s))
        } else {
            // only the coordinator's collectives cost by size within a rank
            let collective = (from == coordinator || to == coordinator) && to + 1 != self.senders.len();
            let bytes = if collective { encoded_len(&msg)? } else { 0 };
            let arrival = self.clocks.charge_send(from, to, bytes);
            (msg, arrival)
        };
        self.clocks.exclude_cpu(from, t0.elapsed().as_secs_f64());
        Ok(out)
    }
}

impl<const D: usize> Transport<D> for EmulatedTransport<D> {
    type Rx = LocalReceiver<D>;

    fn send(&self, from: usize, to: usize, msg: Message<D>) -> Result<(), TransportError> {
        let n = self.senders.len();
        let tx = self.senders.get(to).ok_or(TransportError::NoEndpoint { to, n })?;
        let kind = msg.kind();
        let (msg, arrival) = if self.clocks.encodes() {
            self.charge_serialised(from, to, msg)?
        } else {
            // frames to the writer never delay anyone: do not pay for sizing them
            let bytes = if to + 1 == n { 0 } else { encoded_len(&msg)? };
            (msg, self.clocks.charge_send(from, to, bytes))
        };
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulate::thread_cpu_s;
    use crate::emulate::{ActorClock, NetworkModel};

    /// A message of about `k` × 40 bytes.
    fn rows(k: usize) -> Message<2> {
        Message::ProbeRows((0..k).map(|i| (i as u32, vec![i as f64 * 0.5; 4])).collect())
    }

    /// Cells 0, 1 on rank 0 and 2, 3 on rank 1 (coordinator 4, writer 5) on a network with
    /// no LogGP cost (`custom`): every virtual second comes from serialisation.
    fn two_ranks() -> (Arc<Clocks>, Arc<EmulatedTransport<2>>, Vec<LocalReceiver<2>>) {
        let net = NetworkModel::parse("custom").unwrap();
        assert!(net.encode, "serialisation is charged by default");
        let clocks = Arc::new(Clocks::new(net, vec![0, 0, 1, 1], 2));
        let (t, rxs) = EmulatedTransport::<2>::new(6, clocks.clone());
        (clocks, t, rxs)
    }

    /// Sends `rows(k)` from cell 0 (rank 0) to cell 2 (rank 1) on fresh clocks: (the
    /// sender's clock after it, the time from the message's leaving to its hand-over).
    fn encode_decode_s(k: usize) -> (f64, f64) {
        let (clocks, t, mut rxs) = two_ranks();
        t.send(0, 2, rows(k)).unwrap();
        let env = rxs[2].rx.try_recv().unwrap();
        assert!(matches!(&env.msg, Message::ProbeRows(r) if r.len() == k && r[k - 1].1[3] == (k - 1) as f64 * 0.5));
        let sent = clocks.now(0);
        (sent, env.arrival_vt.unwrap() - sent)
    }

    #[test]
    fn an_inter_rank_message_is_charged_its_encoding_and_decoding() {
        let (enc_small, dec_small) = encode_decode_s(100);
        let (enc_big, dec_big) = encode_decode_s(100_000);
        assert!(enc_small > 0.0 && dec_small > 0.0, "{enc_small:e} {dec_small:e}");
        // 1000 times the bytes: far more than 5 times the CPU time
        assert!(enc_big > 5.0 * enc_small, "encode {enc_small:e} -> {enc_big:e} s");
        assert!(dec_big > 5.0 * dec_small, "decode {dec_small:e} -> {dec_big:e} s");
        // both of the order of the measured cost of doing it (the same work, timed here on
        // this thread's CPU clock): the charge is a measurement, not a model. The band is
        // wide (1/20 to 20 times) because two timings of the same work differ by several
        // times on a shared 2-core machine (7.7x was seen with a 5x band); a charge from a
        // bandwidth model or a constant would be off by orders of magnitude at 100 000 rows
        let t0 = thread_cpu_s();
        let b = encode_for_network(0, 2, &rows(100_000)).unwrap();
        let t1 = thread_cpu_s();
        let _m: Message<2> = decode_from_network(&b).unwrap();
        let t2 = thread_cpu_s();
        assert!(
            enc_big > 0.05 * (t1 - t0) && enc_big < 20.0 * (t1 - t0),
            "{enc_big:e} vs {:e}",
            t1 - t0
        );
        assert!(
            dec_big > 0.05 * (t2 - t1) && dec_big < 20.0 * (t2 - t1),
            "{dec_big:e} vs {:e}",
            t2 - t1
        );
    }

    #[test]
    fn the_decoding_holds_the_receiving_rank_s_core() {
        let (clocks, t, mut rxs) = two_ranks();
        t.send(0, 2, rows(100_000)).unwrap();
        let at = rxs[2].rx.try_recv().unwrap().arrival_vt.unwrap();
        let decode = at - clocks.now(0);
        // cell 3 (rank 1, clock 0, did not take the message) waits for the core: the
        // decoding was booked on it after the arrival of the undecoded message
        let mut c3 = ActorClock::new(clocks.clone(), 3);
        c3.charge();
        let before = clocks.now(3);
        let cpu0 = thread_cpu_s();
        let mut x = 0u64;
        while thread_cpu_s() - cpu0 < 2.0 * at {
            x = x.wrapping_add(1);
        }
        assert!(x > 0);
        c3.charge();
        assert!(
            c3.take_core_wait() >= 0.9 * decode,
            "cell 3 did not wait for the decoding"
        );
        assert!(clocks.now(3) - before >= 2.0 * at + 0.9 * decode);
    }

    #[test]
    fn an_intra_rank_message_costs_nothing() {
        let (clocks, t, mut rxs) = two_ranks();
        let (a, b) = (rows(100_000), rows(100_000));
        let mut clock = ActorClock::new(clocks.clone(), 0);
        clock.charge();
        let c0 = clocks.now(0);
        // to a cell of its rank and to the coordinator (rank 0, sized for its tree hops)
        t.send(0, 1, a).unwrap();
        t.send(0, 4, b).unwrap();
        clock.charge();
        let charged = clocks.now(0) - c0;
        assert_eq!(rxs[1].rx.try_recv().unwrap().arrival_vt, Some(c0));
        assert!(rxs[4].rx.try_recv().unwrap().arrival_vt.is_some());
        // the sizing's CPU time is not charged to the sender
        let m = rows(100_000);
        let t0 = thread_cpu_s();
        encoded_len(&m).unwrap();
        let sizing = thread_cpu_s() - t0;
        assert!(charged < 0.25 * sizing, "charged {charged:e} s, sizing {sizing:e} s");
        assert_eq!(clock.take_core_wait(), 0.0);
    }

    #[test]
    fn without_encode_the_old_model_is_kept() {
        let net = NetworkModel::parse("custom,encode=0").unwrap();
        assert!(!net.encode);
        let clocks = Arc::new(Clocks::new(net, vec![0, 1], 2));
        let (t, mut rxs) = EmulatedTransport::<2>::new(4, clocks.clone());
        t.send(0, 1, rows(10_000)).unwrap();
        assert_eq!(rxs[1].rx.try_recv().unwrap().arrival_vt, Some(0.0));
        assert_eq!(clocks.now(0), 0.0);
    }
}
