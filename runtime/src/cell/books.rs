//! The time books of a cell: every phase is booked as compute, wait or exchange, in wall
//! seconds or, on an emulated network, in virtual seconds (with the phase's trace event for
//! the first `trace_steps` steps).

use std::time::Instant;

use super::Cell;
use crate::message::TraceEvent;
use crate::transport::{Envelope, Transport};

/// Where a phase's time is booked.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Cat {
    Compute,
    Wait,
    Exchange,
}

/// When a phase started: wall clock, and the virtual clock when emulating.
#[derive(Clone, Copy)]
pub(super) struct Stamp {
    pub(super) wall: Instant,
    pub(super) vt: f64,
}

impl Cat {
    fn name(self) -> &'static str {
        match self {
            Cat::Compute => "compute",
            Cat::Wait => "wait",
            Cat::Exchange => "exchange",
        }
    }
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// The start of an interval. On virtual clocks it is the last charge (the end of the
    /// last interval, or a send since): the instructions in between are booked with this
    /// interval (see [`Self::book`]), and reading the thread's CPU clock here as well would
    /// cost a system call per interval (≈ 1 µs, the emulator's own cost, not the run's).
    /// Before any wait the clock is charged ([`Self::collect`]), so no other actor's CPU time
    /// on this thread is ever booked here.
    pub(super) fn stamp(&mut self) -> Stamp {
        let vt = match self.clock.as_ref() {
            Some(c) => c.now(),
            None => 0.0,
        };
        Stamp {
            wall: Instant::now(),
            vt,
        }
    }

    /// Books the interval from `start` to now as `name` in `cat`.
    pub(super) fn book(&mut self, name: &'static str, cat: Cat, start: Stamp) {
        let (ts_us, dur, booked) = match self.clock.as_mut() {
            Some(c) => {
                if cat != Cat::Wait {
                    c.charge();
                }
                let core_wait = c.take_core_wait();
                self.wait_s += core_wait;
                // the few instructions between the last interval and this one (and a send
                // made outside any interval) are booked with this interval, so that the
                // books add up to the clock's advance exactly
                let now = c.now();
                let booked = (now - self.booked_to.min(start.vt) - core_wait).max(0.0);
                self.booked_to = now;
                (start.vt * 1e6, (now - start.vt - core_wait).max(0.0), booked)
            }
            None => {
                let dur = (Instant::now() - start.wall).as_secs_f64();
                ((start.wall - self.epoch).as_secs_f64() * 1e6, dur, dur)
            }
        };
        match cat {
            Cat::Compute => self.compute_s += booked,
            Cat::Wait => self.wait_s += booked,
            Cat::Exchange => self.exchange_s += booked,
        }
        if self.step < self.trace_steps {
            self.trace.push(TraceEvent {
                name: name.into(),
                cat: cat.name().into(),
                ts_us,
                dur_us: dur * 1e6,
                step: self.step,
            });
        }
    }
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// A stamp on the cell's clock, seconds: virtual when emulating, else wall since the
    /// run's epoch.
    pub(super) fn clock_s(&self, st: &Stamp) -> f64 {
        match self.clock {
            Some(_) => st.vt,
            None => st.wall.saturating_duration_since(self.epoch).as_secs_f64(),
        }
    }

    /// When a message reached this cell's mailbox, on the cell's clock: the modelled arrival
    /// when emulating, else when the transport delivered it (a held-back message when it was
    /// released).
    pub(super) fn arrival_s(&self, env: &Envelope<D>) -> f64 {
        match (self.clock.as_ref(), env.arrival_vt) {
            (Some(_), Some(vt)) => vt,
            _ => env
                .deliver_at
                .unwrap_or(env.sent)
                .saturating_duration_since(self.epoch)
                .as_secs_f64(),
        }
    }

    /// The cell's sends of an exchange are done: it is in flight from now on.
    pub(super) fn exchange_sent(&mut self) {
        let now = self.stamp();
        self.in_flight = Some(self.clock_s(&now));
        self.own_span = None;
    }

    /// Own-pair work booked since `start` (the interval that just ended): inner work, and
    /// the span that hides an exchange in flight.
    pub(super) fn own_work(&mut self, start: Stamp) {
        let (a, b) = (self.clock_s(&start), self.clock_s(&self.stamp_now()));
        self.overlap.inner_s += (b - a).max(0.0);
        if self.in_flight.is_some() {
            self.own_span = Some(match self.own_span {
                Some((a0, _)) => (a0, b),
                None => (a, b),
            });
        }
    }

    /// Boundary (own–halo pair) work booked since `start`.
    pub(super) fn boundary_work(&mut self, start: Stamp) {
        let (a, b) = (self.clock_s(&start), self.clock_s(&self.stamp_now()));
        self.overlap.boundary_s += (b - a).max(0.0);
    }

    /// The exchange in flight was received: its messages `got` arrived, and the cell waited
    /// from `wait_start` until now. Books its communication time, the part of it the own
    /// work hid, and the exposed wait ([`crate::report::OverlapBooks`]).
    pub(super) fn exchange_received(&mut self, got: &[Envelope<D>], wait_start: Stamp) {
        let Some(sent) = self.in_flight.take() else {
            return;
        };
        let now = self.clock_s(&self.stamp_now());
        let arrived = got.iter().map(|e| self.arrival_s(e)).fold(sent, f64::max).min(now);
        let comm = (arrived - sent).max(0.0);
        let hidden = match self.own_span.take() {
            Some((a, b)) => (arrived.min(b) - a.max(sent)).max(0.0).min(comm),
            None => 0.0,
        };
        // the part of the communication the cell spent waiting (not the executor's delay in
        // resuming it after the last halo arrived)
        let waited = (arrived - self.clock_s(&wait_start).max(sent)).max(0.0).min(comm);
        let o = &mut self.overlap;
        o.comm_s += comm;
        o.hidden_s += hidden;
        o.exposed_wait_s += waited;
        o.exchanges += 1;
        if self.step < self.trace_steps && comm > 0.0 {
            self.trace.push(TraceEvent {
                name: "halos in flight".into(),
                cat: "comm".into(),
                ts_us: sent * 1e6,
                dur_us: comm * 1e6,
                step: self.step,
            });
        }
    }

    /// The clock now (after the last booking), without charging it.
    fn stamp_now(&self) -> Stamp {
        Stamp {
            wall: Instant::now(),
            vt: self.clock.as_ref().map_or(0.0, |c| c.now()),
        }
    }
}
