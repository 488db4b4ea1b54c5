//! Output snapshots of a particle store (the single-cell driver) and of a merged frame (the
//! runtime's writer).

use csph_physics::Vector;
use csph_physics::store::Particles;
use csph_runtime::MergedFrame;

use crate::output::Snapshot;

/// A vector padded to 3 components.
pub(crate) fn pad<const D: usize>(v: &Vector<D>) -> [f64; 3] {
    let mut a = [0.0; 3];
    a[..D].copy_from_slice(v.as_slice());
    a
}

/// Copies a store into a snapshot ordered by particle id.
pub fn snapshot_of<const D: usize>(p: &Particles<D>, time: f64, step: u64) -> Snapshot {
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by_key(|&i| p.id[i]);
    let col = |f: &[f64]| order.iter().map(|&i| f[i]).collect::<Vec<f64>>();
    let mut snap = Snapshot {
        dim: D,
        time,
        step,
        x: order.iter().map(|&i| pad(&p.x[i])).collect(),
        v: order.iter().map(|&i| pad(&p.v[i])).collect(),
        scalars: vec![
            ("rho".into(), col(&p.rho)),
            ("p".into(), col(&p.p)),
            ("e".into(), col(&p.e)),
            ("m".into(), col(&p.m)),
            ("h".into(), col(&p.h)),
            ("material".into(), order.iter().map(|&i| p.material[i] as f64).collect()),
        ],
        tensors: vec![],
    };
    if let Some(sf) = p.solid.as_ref() {
        add_solid_fields(&mut snap, &order, &p.p, sf);
    }
    snap
}

/// The snapshot of a merged frame (already ordered by id).
pub fn snapshot_of_frame<const D: usize>(f: &MergedFrame<D>) -> Snapshot {
    let p = &f.particles;
    let mut snap = Snapshot {
        dim: D,
        time: f.time,
        step: f.step,
        x: p.x.iter().map(pad).collect(),
        v: p.v.iter().map(pad).collect(),
        scalars: vec![
            ("rho".into(), p.rho.clone()),
            ("p".into(), p.p.clone()),
            ("e".into(), p.e.clone()),
            ("m".into(), p.m.clone()),
            ("h".into(), p.h.clone()),
            ("material".into(), p.material.iter().map(|&m| m as f64).collect()),
            ("cell".into(), f.cell.iter().map(|&c| c as f64).collect()),
        ],
        tensors: vec![],
    };
    if let Some(sf) = p.solid.as_ref() {
        let order: Vec<usize> = (0..p.len()).collect();
        add_solid_fields(&mut snap, &order, &p.p, sf);
    }
    snap
}

/// Appends the solid block's output fields to a snapshot (particles in `order`): the von
/// Mises stress, plastic strain, temperature, damage, failure flag and the Cauchy stress
/// tensor `σ = −p I + S` (tension positive).
pub fn add_solid_fields<const D: usize>(
    snap: &mut Snapshot,
    order: &[usize],
    p: &[f64],
    sf: &csph_physics::store::SolidFields<D>,
) {
    use csph_physics::strength::equivalent_stress;
    let col = |f: &dyn Fn(usize) -> f64| order.iter().map(|&i| f(i)).collect::<Vec<f64>>();
    snap.scalars
        .push(("sigma_eq".into(), col(&|i| equivalent_stress(&sf.s[i]))));
    snap.scalars.push(("eps_p".into(), col(&|i| sf.eps_p[i])));
    snap.scalars.push(("temperature".into(), col(&|i| sf.temperature[i])));
    snap.scalars.push(("damage".into(), col(&|i| sf.damage[i])));
    snap.scalars
        .push(("failed".into(), col(&|i| f64::from(u8::from(sf.failed[i])))));
    let stress = order
        .iter()
        .map(|&i| {
            let s = &sf.s[i];
            [
                s[(0, 0)] - p[i],
                s[(1, 1)] - p[i],
                s[(2, 2)] - p[i],
                s[(0, 1)],
                s[(1, 2)],
                s[(2, 0)],
            ]
        })
        .collect();
    snap.tensors.push(("stress".into(), stress));
}
