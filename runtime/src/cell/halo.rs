//! Halos: choosing the members a cell sends on each link (at a rebuild), packing them (full
//! halos after a rebuild, state refreshes on plain steps, gradients for second order),
//! receiving and unpacking the neighbours' halos, and the halo pair lists.

use csph_physics::Vector;
use csph_physics::halo::Halo;

use super::Cell;
use super::books::Cat;
use crate::error::{FailureKind, StepFailure};
use crate::message::{HaloGradients, HaloState, Message};
use crate::transport::Transport;

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// Halo members per link: the particles that can pair with one of the peer's, i.e.
    /// within reach · (h_i + the peer's largest h)/2 of the bisector (a pair crosses it).
    pub(super) fn choose_halo_members(&mut self, peer_h: &[f64]) {
        let g = self.generator;
        self.send_idx = vec![Vec::new(); self.links.len()];
        let half_reach = 0.5 * self.stepper.reach_factor();
        for (l, link) in self.links.iter().enumerate() {
            let d = link.image - g;
            let dist = d.norm();
            let idx = &mut self.send_idx[l];
            if dist > 0.0 {
                let nrm = d / dist;
                let mid = (g + link.image) * 0.5;
                for (i, (x, &h)) in self.p.x.iter().zip(&self.p.h).enumerate() {
                    if (x - mid).dot(&nrm) > -half_reach * (h + peer_h[l]) {
                        idx.push(i as u32);
                    }
                }
            } else {
                idx.extend(0..self.p.len() as u32);
            }
        }
    }

    /// Full halos to every link, in the members chosen at the last rebuild (after its drift,
    /// or at the end of the last step), from the current state.
    pub(super) fn send_full_halos(&mut self, step: u64) -> Result<(), StepFailure> {
        let t = self.stamp();
        let n_links = self.links.len();
        let shifts: Vec<Vector<D>> = self.links.iter().map(|l| l.shift(&self.domain)).collect();
        self.halos = vec![Halo::default(); n_links];
        self.halo_pairs = vec![Vec::new(); n_links];
        for (l, shift) in shifts.iter().enumerate() {
            let minus = -shift;
            let mut halo = Halo::<D>::default();
            for &i in &self.send_idx[l] {
                halo.push_from(&self.p, i as usize, &minus);
            }
            let msg = Message::HaloFull {
                step,
                offset: self.links[l].offset,
                halo,
            };
            self.deliver(self.links[l].peer, msg)?;
        }
        self.book("send full halos", Cat::Exchange, t);
        Ok(())
    }

    /// State refreshes to every link (a plain step): the members' drifted state, in the
    /// order of the full halos they refresh.
    pub(super) fn send_halo_state(&mut self, step: u64) -> Result<(), StepFailure> {
        let t = self.stamp();
        for l in 0..self.links.len() {
            let shift = self.links[l].shift(&self.domain);
            let idx = &self.send_idx[l];
            let p = &self.p;
            // one exact allocation per column (no growth, no per-particle branch)
            let col = |f: &[f64]| -> Vec<f64> { idx.iter().map(|&i| f[i as usize]).collect() };
            let mut st = HaloState::<D> {
                x: idx.iter().map(|&i| p.x[i as usize] - shift).collect(),
                v: idx.iter().map(|&i| p.v[i as usize]).collect(),
                rho: col(&p.rho),
                p: col(&p.p),
                c: col(&p.c),
                e: col(&p.e),
                h: col(&p.h),
                ..Default::default()
            };
            if let Some(sf) = p.solid.as_ref() {
                st.s = idx
                    .iter()
                    .map(|&i| csph_physics::strength::in_plane_block::<D>(&sf.s[i as usize]))
                    .collect();
                st.failed = idx.iter().map(|&i| sf.failed[i as usize]).collect();
                if let Some(k) = sf.kernel_tensors() {
                    st.kernel_h = idx.iter().map(|&i| k[i as usize]).collect();
                }
            }
            let msg = Message::HaloState {
                step,
                offset: self.links[l].offset,
                state: st,
            };
            self.deliver(self.links[l].peer, msg)?;
        }
        self.book("send halo state", Cat::Exchange, t);
        Ok(())
    }

    /// The members' gradients (and correction matrices, deformation gradients) to every
    /// link (second order).
    pub(super) fn send_gradient_halos(&mut self, step: u64) -> Result<(), StepFailure> {
        let t = self.stamp();
        for l in 0..self.links.len() {
            let idx = &self.send_idx[l];
            let mut g = HaloGradients::<D>::default();
            if let Some(src) = self.p.grad.as_ref() {
                g.rho = idx.iter().map(|&i| src.rho[i as usize]).collect();
                g.p = idx.iter().map(|&i| src.p[i as usize]).collect();
                g.v = idx.iter().map(|&i| src.v[i as usize]).collect();
            }
            if let Some(src) = self.p.kcorr.as_ref() {
                g.kcorr = idx.iter().map(|&i| src[i as usize]).collect();
            }
            if let Some(sf) = self.p.solid.as_ref()
                && sf.f_def.len() == self.p.len()
            {
                g.f_def = idx.iter().map(|&i| sf.f_def[i as usize]).collect();
            }
            let msg = Message::HaloGrad {
                step,
                offset: self.links[l].offset,
                grad: g,
            };
            self.deliver(self.links[l].peer, msg)?;
        }
        self.book("send halo gradients", Cat::Exchange, t);
        Ok(())
    }

    /// The link a halo from cell `from` with the sender's image `offset` arrives on.
    fn link_of(&self, from: usize, offset: &Vector<D>) -> Option<usize> {
        self.links.iter().position(|l| l.peer == from && l.offset == -offset)
    }

    /// Awaits the halos of step `step` (full ones after a rebuild) and unpacks them onto
    /// their links; after a rebuild, also the halo pair lists.
    pub(super) async fn receive_halos(&mut self, step: u64, full: bool) -> Result<(), StepFailure> {
        let t = self.stamp();
        let n = self.links.len();
        let got = self
            .collect(n, |m| match m {
                Message::HaloFull { step: s, .. } => full && *s == step,
                Message::HaloState { step: s, .. } => !full && *s == step,
                _ => false,
            })
            .await?;
        self.book("await halos", Cat::Wait, t);
        self.exchange_received(&got, t);
        let t = self.stamp();
        let off_link = |from| FailureKind::HaloOffLink { what: "halo", from };
        for env in got {
            match env.msg {
                Message::HaloFull { offset, halo, .. } => {
                    let l = self
                        .link_of(env.from, &offset)
                        .ok_or_else(|| self.fail(off_link(env.from)))?;
                    self.halos[l] = halo;
                }
                Message::HaloState { offset, state, .. } => {
                    let l = self
                        .link_of(env.from, &offset)
                        .ok_or_else(|| self.fail(off_link(env.from)))?;
                    let h = &mut self.halos[l];
                    if state.x.len() != h.len() {
                        let kind = FailureKind::HaloRefreshSize {
                            from: env.from,
                            got: state.x.len(),
                            expected: h.len(),
                        };
                        return Err(self.fail(kind));
                    }
                    (h.x, h.v, h.rho, h.p, h.c, h.e, h.h) =
                        (state.x, state.v, state.rho, state.p, state.c, state.e, state.h);
                    if !state.s.is_empty() {
                        (h.s, h.failed) = (state.s, state.failed);
                    }
                    if !state.kernel_h.is_empty() {
                        h.kernel_h = state.kernel_h;
                    }
                }
                _ => {}
            }
        }
        self.book("unpack halos", Cat::Exchange, t);
        if full {
            self.pair_halos()?;
        }
        Ok(())
    }

    /// After full halos: the links that carry nothing are dropped, and the own–halo pair
    /// list of every other link is drawn.
    fn pair_halos(&mut self) -> Result<(), StepFailure> {
        let t = self.stamp();
        let n = self.links.len();
        // A link that carries no halo either way (a migration path only, or a bisector
        // within the global band but beyond the link's own) is dropped until the next
        // rebuild: its two ends see the same two empty lists, so both drop it, and its
        // empty messages and the waits for them go away. The pairs, and their order
        // over the remaining links, are unchanged.
        if (0..n).any(|l| self.send_idx[l].is_empty() && self.halos[l].is_empty()) {
            let keep: Vec<bool> = (0..n)
                .map(|l| !(self.send_idx[l].is_empty() && self.halos[l].is_empty()))
                .collect();
            let mut flags = keep.iter();
            self.links.retain(|_| *flags.next().unwrap_or(&true));
            let mut flags = keep.iter();
            self.send_idx.retain(|_| *flags.next().unwrap_or(&true));
            let mut flags = keep.iter();
            self.halos.retain(|_| *flags.next().unwrap_or(&true));
            let mut flags = keep.iter();
            self.halo_pairs.retain(|_| *flags.next().unwrap_or(&true));
        }
        let n = self.links.len();
        if !self.p.is_empty() {
            for l in 0..n {
                let mut pairs = std::mem::take(&mut self.halo_pairs[l]);
                self.stepper
                    .halo_pairs(&self.p, &self.halos[l], &mut pairs)
                    .map_err(|e| self.phys("halo pairs", e))?;
                self.halo_pairs[l] = pairs;
            }
        }
        self.book("halo pair lists", Cat::Compute, t);
        if let Some(c) = &self.clock {
            let halo: usize = self.halos.iter().map(|h| h.len()).sum();
            c.clocks().note_halo(self.id, self.p.len(), halo);
        }
        Ok(())
    }

    /// Awaits the gradient halos of step `step` and unpacks them onto their halos.
    pub(super) async fn receive_gradients(&mut self, step: u64) -> Result<(), StepFailure> {
        let t = self.stamp();
        let got = self
            .collect(
                self.links.len(),
                |m| matches!(m, Message::HaloGrad { step: s, .. } if *s == step),
            )
            .await?;
        self.book("await gradient halos", Cat::Wait, t);
        self.exchange_received(&got, t);
        let t = self.stamp();
        for env in got {
            if let Message::HaloGrad { offset, grad, .. } = env.msg {
                let l = self.link_of(env.from, &offset).ok_or_else(|| {
                    self.fail(FailureKind::HaloOffLink {
                        what: "gradients",
                        from: env.from,
                    })
                })?;
                let h = &mut self.halos[l];
                let ok = |len: usize| len == 0 || len == h.len();
                if !(ok(grad.rho.len()) && ok(grad.kcorr.len()) && ok(grad.f_def.len())) {
                    let kind = FailureKind::GradientHaloSize {
                        from: env.from,
                        got: [grad.rho.len(), grad.kcorr.len(), grad.f_def.len()],
                        expected: h.len(),
                    };
                    return Err(self.fail(kind));
                }
                (h.grad_rho, h.grad_p, h.grad_v, h.kcorr) = (grad.rho, grad.p, grad.v, grad.kcorr);
                h.f_def = grad.f_def;
            }
        }
        self.book("unpack gradient halos", Cat::Exchange, t);
        Ok(())
    }
}
