//! A cell's messages: sending (to itself straight into the stash), awaiting the messages a
//! phase needs while stashing the others, and gathering from the children in the tree.

use std::time::Instant;

use super::Cell;
use super::books::{Cat, Stamp};
use crate::error::{FailureKind, StepFailure};
use crate::message::Message;
use crate::transport::{Envelope, Receiver, Transport};

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// Sends `msg` to endpoint `to` over the transport.
    pub(super) fn send(&mut self, to: usize, msg: Message<D>) -> Result<(), StepFailure> {
        if let Some(c) = self.clock.as_mut() {
            // the message leaves after the packing done so far
            c.charge();
        }
        self.transport
            .send(self.id, to, msg)
            .map_err(|e| self.fail(FailureKind::Transport(e)))
    }

    /// Sends a cell-to-cell message; to itself it goes straight to the stash.
    pub(super) fn deliver(&mut self, to: usize, msg: Message<D>) -> Result<(), StepFailure> {
        if to == self.id {
            let arrival_vt = self.clock.as_mut().map(|c| {
                c.charge();
                c.now()
            });
            self.pending.push(Envelope {
                from: self.id,
                sent: Instant::now(),
                deliver_at: None,
                msg,
                arrival_vt,
            });
            Ok(())
        } else {
            self.send(to, msg)
        }
    }

    /// Waits for `count` messages accepted by `want`, stashing others; an abort ends the wait.
    pub(super) async fn collect(
        &mut self,
        count: usize,
        want: impl Fn(&Message<D>) -> bool,
    ) -> Result<Vec<Envelope<D>>, StepFailure> {
        let mut got = Vec::with_capacity(count);
        let mut k = 0;
        while k < self.pending.len() && got.len() < count {
            if want(&self.pending[k].msg) {
                got.push(self.pending.remove(k));
            } else {
                k += 1;
            }
        }
        if got.len() < count
            && let Some(c) = self.clock.as_mut()
        {
            // this cell's CPU time up to the wait is its own; other actors run during it
            c.charge();
        }
        while got.len() < count {
            let env = self.rx.recv().await;
            if let Some(c) = self.clock.as_mut() {
                c.resume();
            }
            let env = env.ok_or_else(|| self.fail(FailureKind::Disconnected))?;
            if let Message::Abort(why) = &env.msg {
                return Err(self.fail(FailureKind::Stopped { why: why.clone() }));
            }
            if want(&env.msg) {
                got.push(env);
            } else {
                self.pending.push(env);
            }
        }
        if let Some(c) = self.clock.as_mut() {
            for e in &got {
                c.arrive(e.arrival_vt.unwrap_or(0.0));
            }
        }
        Ok(got)
    }

    /// One message accepted by `want` from each of this cell's children in the tree (none
    /// for a leaf); the wait, from `start` (or now), is booked as `name`.
    pub(super) async fn gather_children(
        &mut self,
        name: &'static str,
        start: Option<Stamp>,
        want: impl Fn(&Message<D>) -> bool,
    ) -> Result<Vec<Message<D>>, StepFailure> {
        let kids = self.tree.children(self.id).len();
        if kids == 0 {
            return Ok(Vec::new());
        }
        let t = match start {
            Some(t) => t,
            None => self.stamp(),
        };
        let got = self.collect(kids, want).await?;
        self.book(name, Cat::Wait, t);
        Ok(got.into_iter().map(|e| e.msg).collect())
    }
}
