//! A rebuild step's rounds: the cells' geometry gathered, a band round where the band hint
//! falls short, and the neighbour links drawn from the cells' needs and sent down the tree.

use csph_physics::Vector;

use super::Coordinator;
use crate::error::CoordinatorError;
use crate::geometry::links_from_needs;
use crate::message::{Message, Topology};
use crate::transport::Transport;

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    /// A rebuild step's rounds: the links drawn (on `gens`, or the current generators), the
    /// rebuild counted.
    pub(super) async fn rebuild_round(&mut self, gens: Option<Vec<Vector<D>>>) -> Result<(), CoordinatorError> {
        let gens = gens.unwrap_or_else(|| self.state.generators.clone());
        self.draw_links(&gens).await?;
        if let Some(c) = self.clock.as_mut() {
            c.charge();
        }
        self.state.rebuilds += 1;
        Ok(())
    }

    /// Rebuild steps: gathers the cells' h_max and their link needs for the command's band
    /// hint; where the exact band (`reach · h_max`) exceeds the hint, or there was none,
    /// broadcasts the band and gathers the needs again. Sends each cell its links (each need
    /// within the band, with its reverse).
    async fn draw_links(&mut self, gens: &[Vector<D>]) -> Result<(), CoordinatorError> {
        let geo = self.gather(|m| matches!(m, Message::Geometry(_))).await?;
        let mut h_of = vec![f64::NAN; self.n];
        let mut hints = Vec::new();
        let mut needs = Vec::new();
        for m in geo {
            if let Message::Geometry(g) = m {
                for (c, h) in g.h_max {
                    if let Some(slot) = h_of.get_mut(c as usize) {
                        *slot = h;
                    }
                }
                hints.push(g.hint);
                needs.extend(g.needs);
            }
        }
        if let Some(c) = h_of.iter().position(|h| h.is_nan()) {
            return Err(CoordinatorError::NoSmoothingLength { cell: c });
        }
        let h_max = h_of.iter().cloned().fold(0.0, f64::max);
        let band = self.reach * h_max;
        let hint = hints
            .first()
            .copied()
            .flatten()
            .filter(|_| hints.windows(2).all(|w| w[0] == w[1]));
        if !hint.is_some_and(|b| band <= b) {
            tracing::debug!(
                step = self.state.step,
                band,
                ?hint,
                "no band hint, or short: a band round"
            );
            self.state.band_rounds += 1;
            self.send_down(&Message::Band(band))?;
            let got = self.gather(|m| matches!(m, Message::Needs(_))).await?;
            needs = got
                .into_iter()
                .flat_map(|m| match m {
                    Message::Needs(v) => v,
                    _ => Vec::new(),
                })
                .collect();
        }
        self.state.links = links_from_needs(gens, &needs, band, &self.domain);
        // who sends whom migrants: the cells' own migration paths
        let mut senders = vec![Vec::new(); self.n];
        for nd in needs.iter().filter(|nd| nd.migrates && nd.cell != nd.peer) {
            if let Some(s) = senders.get_mut(nd.peer as usize) {
                s.push(nd.cell);
            }
        }
        for s in &mut senders {
            s.sort_unstable();
            s.dedup();
        }
        // a cell's largest h after the migration: its own and its migrants', which come
        // along its links
        let h_after: Vec<f64> = self
            .state
            .links
            .iter()
            .enumerate()
            .map(|(c, links)| links.iter().map(|l| h_of[l.peer]).fold(h_of[c], f64::max))
            .collect();
        // each child gets the links of its subtree
        let kids = self.tree.children(self.me());
        let mut down: Vec<Vec<(u32, Topology<D>)>> = kids.clone().map(|_| Vec::new()).collect();
        for (c, links) in self.state.links.iter().enumerate() {
            let child = self
                .tree
                .child_towards(self.me(), c)
                .ok_or(CoordinatorError::NotInTree { cell: c })?;
            let topo = Topology {
                links: links.clone(),
                peer_h: links.iter().map(|l| h_after[l.peer]).collect(),
                own_h: h_after[c],
                senders: std::mem::take(&mut senders[c]),
            };
            down[child - kids.start].push((c as u32, topo));
        }
        for (child, v) in kids.zip(down) {
            self.send(child, Message::Topology(v))?;
        }
        Ok(())
    }
}
