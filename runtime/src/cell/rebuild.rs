//! A rebuild's rounds: the geometry report up the tree, the halo band (a second round where
//! the hint fell short), the new links down the tree, the migration of every particle to
//! the cell of its nearest generator image, the pair list and the halo members per link.
//! An early rebuild runs after the drift of a rebuild step; a late one
//! (`decomposition.late_rebuild`) sends its geometry after the drift and takes its links
//! after the kick.

use std::collections::BTreeMap;

use csph_physics::Vector;

use super::Cell;
use super::books::Cat;
use crate::error::{FailureKind, StepFailure};
use crate::geometry::{GeneratorGrid, LinkNeed, Target, link_needs};
use crate::message::{GeometryReport, Message, ParticleBatch, StepCommand, Topology};
use crate::transport::{Envelope, Transport};

/// Margin of a late rebuild's smoothing-length bound over its prediction a step ahead. The
/// prediction uses the last force pass's rates, the step ends with new ones: at a wall the
/// jet's largest h ended up to 0.3 % above it. A cell that ends above the bound declares its
/// next step stale (a redo), so the margin buys fewer redos, not correctness; it widens the
/// halo bands by the same fraction of the margin's h.
const LATE_H_MARGIN: f64 = 1.02;

/// A rebuild's geometry between its report and its links.
pub(super) struct Drawn<const D: usize> {
    grid: GeneratorGrid<D>,
    /// The band hint the link needs were drawn for.
    hint: Option<f64>,
    /// For the hint: each particle's new cell, and the links this cell needs.
    drawn: Option<(Vec<Target<D>>, Vec<LinkNeed<D>>)>,
    /// The smoothing length this cell reports.
    h_max: f64,
}

/// What [`Cell::depart`] did before the links came: how many particles stayed, and each way
/// out (a particle taking it, its cell and image offset), which must be on a link.
struct Departure<const D: usize> {
    n_kept: usize,
    moves: Vec<(usize, usize, Vector<D>)>,
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// The generators of a (late) rebuild command; this cell's becomes its generator.
    pub(super) fn take_generators<'c>(&mut self, cmd: &'c StepCommand<D>) -> Result<&'c [Vector<D>], StepFailure> {
        let gens = cmd
            .generators
            .as_deref()
            .filter(|g| g.len() > self.id)
            .ok_or_else(|| StepFailure::new(cmd.step, self.id, FailureKind::NoGenerators))?;
        self.generator = gens[self.id];
        Ok(gens)
    }

    /// An early rebuild (after the drift of step `step`, which tags its messages): the
    /// geometry report, the links, the migration, the pair list, the halo choice and the
    /// full halos, one after another.
    pub(super) async fn rebuild_phase(
        &mut self,
        step: u64,
        gens: &[Vector<D>],
        hint: Option<f64>,
    ) -> Result<(), StepFailure> {
        let h_max = self.p.h.iter().cloned().fold(0.0, f64::max);
        let mut drawn = self.draw_geometry(gens, hint, h_max);
        self.report_geometry(&mut drawn).await?;
        self.receive_links(step, drawn, false).await?;
        self.send_full_halos(step)
    }

    /// A late rebuild's geometry, right after the drift of a step of `dt` commanded late (the
    /// positions are the step's final ones), so that its links round runs during the force
    /// pass; the smoothing lengths are bounded by their prediction a step ahead (checked at
    /// the end). (A pipelined run's tree is flat: no cell waits here for children.)
    pub(super) async fn start_late_rebuild(&mut self, cmd: &StepCommand<D>, dt: f64) -> Result<Drawn<D>, StepFailure> {
        let gens = self.take_generators(cmd)?;
        let h_bound = LATE_H_MARGIN * self.stepper.h_max_within(&self.p, dt);
        let mut d = self.draw_geometry(gens, cmd.band_hint, h_bound);
        self.report_geometry(&mut d).await?;
        Ok(d)
    }

    /// The rest of a late rebuild, after the kick: links, migration, pair list and halo
    /// members; the next step sends full halos after its drift.
    pub(super) async fn finish_late_rebuild(&mut self, step: u64, d: Drawn<D>) -> Result<(), StepFailure> {
        self.receive_links(step, d, true).await?;
        self.full_due = true;
        Ok(())
    }

    /// The geometry of a rebuild on `gens`: the generator grid and, for the band `hint`,
    /// where each particle goes and the links that takes (before the particles move), so
    /// that most rebuilds need no band round. `h_max` is the smoothing length this cell
    /// reports.
    fn draw_geometry(&mut self, gens: &[Vector<D>], hint: Option<f64>, h_max: f64) -> Drawn<D> {
        let t = self.stamp();
        let grid = GeneratorGrid::new(gens, &self.domain);
        self.book("geometry", Cat::Compute, t);
        let t = self.stamp();
        let drawn = hint.map(|b| link_needs(self.id, &self.p.x, &grid, b));
        self.book("link needs", Cat::Compute, t);
        Drawn {
            grid,
            hint,
            drawn,
            h_max,
        }
    }

    /// Sends the geometry report of this cell's subtree (its own and its children's, which it
    /// awaits) to its parent in the tree.
    async fn report_geometry(&mut self, d: &mut Drawn<D>) -> Result<(), StepFailure> {
        let mut h_max = vec![(self.id as u32, d.h_max)];
        let mut hinted = d.hint;
        let mut needs = Vec::new();
        for msg in self
            .gather_children("await subtree h_max", None, |m| matches!(m, Message::Geometry(_)))
            .await?
        {
            if let Message::Geometry(r) = msg {
                h_max.extend(r.h_max);
                if r.hint != d.hint {
                    hinted = None;
                }
                needs.extend(r.needs);
            }
        }
        let mine = d.drawn.as_mut().map(|(_, n)| std::mem::take(n)).unwrap_or_default();
        if hinted.is_some() {
            needs.extend(mine);
        } else {
            needs.clear();
        }
        let parent = self.tree.parent(self.id);
        self.send(
            parent,
            Message::Geometry(GeometryReport {
                h_max,
                hint: hinted,
                needs,
            }),
        )
    }

    /// The rest of a rebuild after the geometry report: the halo band (a second round where
    /// the hint fell short), the new links, the migration of every particle to the cell of
    /// its nearest generator image, the pair list and the halo members per link. `late`: at
    /// the end of a step (the particles carry no half-step values; the smoothing lengths the
    /// links were drawn for are checked against the ones the step ended with).
    ///
    /// Where the hint drew each particle's new cell, the leavers are sent and the particles
    /// that stay sorted and paired *before* the links are awaited: a particle's cell is its
    /// nearest generator image, known from the generators alone. Only the check that every
    /// leaver's cell is linked waits for the links, which also name the cells that send this
    /// one migrants (no batch is sent empty). The round's wait for the last cell's needs is
    /// then spent pairing, and no cell waits for a peer's empty batch.
    async fn receive_links(&mut self, step: u64, d: Drawn<D>, late: bool) -> Result<(), StepFailure> {
        let Drawn { grid, drawn, .. } = d;
        let mut early = None;
        // the positions every particle had, for the needs of a band round after they left
        let mut all_x = None;
        if let Some((t, _)) = drawn {
            all_x = Some(self.p.x.clone());
            early = Some(self.depart(step, &t, late)?);
        }
        let (all, targets) = self.await_links(&grid, all_x.as_deref(), early.is_none()).await?;
        drop(all_x);
        let mut topo = self.pass_links_down(all)?;
        if topo.peer_h.len() != topo.links.len() {
            return Err(self.fail(FailureKind::PeerBounds {
                peer_h: topo.peer_h.len(),
                links: topo.links.len(),
            }));
        }
        self.links = std::mem::take(&mut topo.links);
        let peer_h = std::mem::take(&mut topo.peer_h);

        // migration: every particle to the cell of its nearest generator image, on a link
        let departed = match early {
            Some(dep) => dep,
            None => self.depart(step, &targets, late)?,
        };
        self.check_ways_out(&departed)?;
        self.take_migrants(step, &topo.senders, late, topo.own_h).await?;

        let t = self.stamp();
        if !self.p.is_empty() {
            self.stepper
                .rebuild_finish(&mut self.p, departed.n_kept)
                .map_err(|e| self.phys("rebuild", e))?;
        }
        self.choose_halo_members(&peer_h);
        self.book("rebuild: migrant pairs, halo choice", Cat::Compute, t);
        Ok(())
    }

    /// Awaits the links of every cell, after a band round where the coordinator asks for one
    /// (no hint, or it fell short: the needs again, for the exact band, drawn from the
    /// positions `xs` the particles had before they left, or the current ones). Returns the
    /// links and, for a band round of a cell whose particles have not left yet (`draw`),
    /// each particle's new cell.
    async fn await_links(
        &mut self,
        grid: &GeneratorGrid<D>,
        xs: Option<&[Vector<D>]>,
        draw: bool,
    ) -> Result<(Vec<(u32, Topology<D>)>, Vec<Target<D>>), StepFailure> {
        let mut targets = Vec::new();
        let t = self.stamp();
        let mut got = self
            .collect(1, |m| matches!(m, Message::Band(_) | Message::Topology(_)))
            .await?;
        let all = match got.pop() {
            Some(Envelope {
                msg: Message::Topology(all),
                ..
            }) => {
                self.book("await links", Cat::Wait, t);
                all
            }
            Some(Envelope {
                msg: Message::Band(band),
                ..
            }) => {
                self.book("await band", Cat::Wait, t);
                let t = self.stamp();
                for child in self.tree.children(self.id) {
                    self.send(child, Message::Band(band))?;
                }
                let xs = xs.unwrap_or(&self.p.x);
                let (drawn_targets, mut needs) = link_needs(self.id, xs, grid, band);
                if draw {
                    targets = drawn_targets;
                }
                self.book("link needs", Cat::Compute, t);
                for msg in self
                    .gather_children("await subtree needs", None, |m| matches!(m, Message::Needs(_)))
                    .await?
                {
                    if let Message::Needs(v) = msg {
                        needs.extend(v);
                    }
                }
                self.send(self.tree.parent(self.id), Message::Needs(needs))?;
                let t = self.stamp();
                let mut got = self.collect(1, |m| matches!(m, Message::Topology(_))).await?;
                self.book("await links", Cat::Wait, t);
                let Some(Envelope {
                    msg: Message::Topology(all),
                    ..
                }) = got.pop()
                else {
                    return Err(self.fail(FailureKind::Unexpected("links")));
                };
                all
            }
            _ => return Err(self.fail(FailureKind::Unexpected("the halo band or links"))),
        };
        Ok((all, targets))
    }

    /// Keeps this cell's links and passes the rest down the tree.
    fn pass_links_down(&mut self, all: Vec<(u32, Topology<D>)>) -> Result<Topology<D>, StepFailure> {
        let t = self.stamp();
        let kids = self.tree.children(self.id);
        let mut mine = None;
        let mut down: Vec<Vec<(u32, Topology<D>)>> = kids.clone().map(|_| Vec::new()).collect();
        for (c, topo) in all {
            if c as usize == self.id {
                mine = Some(topo);
            } else if let Some(child) = self.tree.child_towards(self.id, c as usize) {
                down[child - kids.start].push((c, topo));
            } else {
                return Err(self.fail(FailureKind::ForeignLinks(c)));
            }
        }
        for (child, v) in kids.clone().zip(down) {
            self.send(child, Message::Topology(v))?;
        }
        self.book("pass links down", Cat::Exchange, t);
        mine.ok_or_else(|| self.fail(FailureKind::NoLinks))
    }

    /// Checks that every way out the leavers took is on a link.
    fn check_ways_out(&mut self, departed: &Departure<D>) -> Result<(), StepFailure> {
        let t = self.stamp();
        if let Some((i, cell, offset)) = departed
            .moves
            .iter()
            .find(|(_, c, o)| !self.links.iter().any(|l| l.peer == *c && l.offset == *o))
        {
            return Err(self.fail(FailureKind::OffLink {
                index: *i,
                to: *cell,
                offset: offset.as_slice().to_vec(),
            }));
        }
        self.book("migrate: send", Cat::Exchange, t);
        Ok(())
    }

    /// Awaits the migrants of step `step` from the cells `senders` the links name and takes
    /// them in. The peers chose their halos for this cell assuming its particles' smoothing
    /// lengths at most `own_h`: a late rebuild's bound was predicted at the drift, so a step
    /// that ended above it declares the next step's list stale (that step is redone as a
    /// rebuild step).
    async fn take_migrants(&mut self, step: u64, senders: &[u32], late: bool, own_h: f64) -> Result<(), StepFailure> {
        let t = self.stamp();
        let mut got = self
            .collect(
                senders.len(),
                |m| matches!(m, Message::Migrate { step: s, .. } if *s == step),
            )
            .await?;
        self.book("await migrants", Cat::Wait, t);
        let t = self.stamp();
        got.sort_by_key(|e| e.from);
        if !got.iter().map(|e| e.from as u32).eq(senders.iter().copied()) {
            return Err(self.fail(FailureKind::Migrants {
                from: got.iter().map(|e| e.from).collect(),
                expected: senders.to_vec(),
            }));
        }
        let (mut kv, mut kr, mut ke) = self.stepper.take_half_step();
        let mut ks = self.stepper.take_solid_half_step();
        for env in got {
            if let Message::Migrate { batch, .. } = env.msg {
                for k in 0..batch.len() {
                    batch.append_to(k, &mut self.p, Some((&mut kv, &mut kr, &mut ke)));
                    if batch.solid.is_some() {
                        ks.push(batch.s_half_of(k));
                    }
                }
            }
        }
        let keep_solid = self.p.solid.is_some();
        self.stepper.set_half_step(kv, kr, ke);
        if keep_solid {
            self.stepper.set_solid_half_step(ks);
        }
        if late && self.p.h.iter().any(|&h| h > own_h) {
            self.h_short = true;
        }
        self.book("migrate: receive", Cat::Exchange, t);
        Ok(())
    }

    /// Sends every particle whose nearest generator image (`targets`, one per particle) is
    /// another cell's, or another image of this one, to that cell (non-empty batches only),
    /// keeps the rest, and sorts and pairs them while the migrants travel.
    fn depart(&mut self, step: u64, targets: &[Target<D>], late: bool) -> Result<Departure<D>, StepFailure> {
        if targets.len() != self.p.len() {
            return Err(self.fail(FailureKind::Targets {
                targets: targets.len(),
                particles: self.p.len(),
            }));
        }
        let t = self.stamp();
        let mut out: BTreeMap<usize, ParticleBatch<D>> = BTreeMap::new();
        let mut moves: Vec<(usize, usize, Vector<D>)> = Vec::new();
        // the particles that stay are compacted in place (most do), the leavers copied out
        let mut stays = vec![false; self.p.len()];
        let mut wrapped: Vec<(usize, Vector<D>)> = Vec::new();
        let (mut kv, mut kr, mut ke) = (Vec::new(), Vec::new(), Vec::new());
        let mut ks = Vec::new();
        {
            let (vh, rh, eh) = self.stepper.half_step();
            // at a step's end the particles are whole: the next drift starts from them
            let has_half = !late && vh.len() == self.p.len();
            let sh = if late { &[][..] } else { self.stepper.solid_half_step() };
            let s_half = |i: usize| sh.get(i).copied().or_else(|| self.p.solid.as_ref().map(|sf| sf.s[i]));
            let zero = Vector::<D>::zeros();
            for (i, target) in targets.iter().enumerate() {
                let half = has_half.then(|| (&vh[i], rh[i], eh[i]));
                let shift = target.shift(&self.domain);
                let moved = target.cell != self.id || shift != zero;
                if moved && !moves.iter().any(|(_, c, o)| *c == target.cell && *o == target.offset) {
                    // each way out is checked against the links when they come
                    moves.push((i, target.cell, target.offset));
                }
                if target.cell == self.id {
                    stays[i] = true;
                    if shift != zero {
                        wrapped.push((i, shift));
                    }
                    let (v, r, e) = half.unwrap_or((&self.p.v[i], self.p.rho[i], self.p.e[i]));
                    kv.push(*v);
                    kr.push(r);
                    ke.push(e);
                    if let Some(s) = s_half(i) {
                        ks.push(s);
                    }
                } else {
                    let b = out.entry(target.cell).or_default();
                    b.push_from(&self.p, i, &shift, half);
                    if let Some(s) = s_half(i) {
                        b.push_s_half(s);
                    }
                }
            }
        }
        for (b, batch) in out {
            self.send(b, Message::Migrate { step, batch })?;
        }
        for (i, shift) in wrapped {
            self.p.x[i] -= shift;
        }
        self.p.retain_mask(&stays);
        // the scratch a fresh store would not have: gradients zero, no correction matrices,
        // no hourglass fits (the next pre-pass recomputes them all)
        let n_kept = self.p.len();
        if let Some(g) = self.p.grad.as_mut() {
            g.clear(n_kept);
        }
        self.p.kcorr = None;
        if let Some(sf) = self.p.solid.as_mut() {
            sf.f_def.clear();
            sf.hg_sums.clear();
        }
        self.book("migrate: send", Cat::Exchange, t);
        // the particles that stay are sorted and paired while the migrants travel (their
        // pairs are added when they have arrived)
        let t = self.stamp();
        self.stepper.set_half_step(kv, kr, ke);
        if self.p.solid.is_some() {
            self.stepper.set_solid_half_step(ks);
        }
        self.stepper.invalidate();
        self.stepper
            .rebuild_start(&mut self.p)
            .map_err(|e| self.phys("rebuild", e))?;
        self.book("rebuild: kept pairs", Cat::Compute, t);
        Ok(Departure { n_kept, moves })
    }
}
