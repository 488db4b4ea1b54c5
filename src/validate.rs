//! Errors of a run against the exact solution its scene declares in `[exact]`.
//!
//! The L1 error of a field q is the volume-weighted mean absolute error over the particles
//! inside the window, `Σ V_i |q_i − q_exact(x_i)| / Σ V_i` with `V_i = m_i/ρ_i`: a particle
//! estimate of `∫|q − q_exact| dV / ∫dV`, so errors of runs at different resolutions (and of
//! different methods) are directly comparable. Beside it, the per-particle L1
//! `Σ |q_i − q_exact(x_i)| / N` (`l1_*_particle`) weighs every particle alike, so the dense
//! shells of a shocked state, which hold many particles and little volume, count as much as
//! the particles there.

use crate::output::Snapshot;
use crate::scene::schema::Exact;
use anyhow::{Result, bail};
use csph_physics::exact::{ExactRiemann, Noh, Primitive, Sedov, gresho};
use serde::Serialize;
use std::fmt;

/// The elastic precursor and plastic shock of a plate-impact run, measured in the target
/// (x > 0) and their exact values. Fronts are located where the particle velocity crosses
/// the middle of each jump (searching from the undisturbed end); the precursor amplitude is
/// the median velocity jump over the middle half of the region between the fronts; the final
/// stress the median longitudinal stress over the middle half behind the plastic front.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct TwoWaveReport {
    /// Particle-velocity jump across the precursor: measured, exact (m/s).
    pub hel_velocity: [f64; 2],
    /// Longitudinal stress of the precursor plateau: measured, exact (Pa).
    pub hel_stress: [f64; 2],
    /// Elastic front position: measured, exact (m).
    pub elastic_front: [f64; 2],
    /// Plastic front position: measured, exact (m).
    pub plastic_front: [f64; 2],
    /// Longitudinal stress behind the plastic front: measured, exact (Pa).
    pub final_stress: [f64; 2],
}

impl TwoWaveReport {
    /// Largest relative error of the five measured quantities (fronts relative to their
    /// distance from the impact plane).
    pub fn worst_relative_error(&self) -> f64 {
        [
            self.hel_velocity,
            self.hel_stress,
            self.elastic_front,
            self.plastic_front,
            self.final_stress,
        ]
        .iter()
        .map(|[m, e]| ((m - e) / e).abs())
        .fold(0.0, f64::max)
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Measures the two-wave structure in the target of a plate-impact snapshot (see
/// [`TwoWaveReport`]); `stress[i]` is the longitudinal stress (compression positive).
fn measure_two_wave(
    snap: &Snapshot,
    stress: &[f64],
    sol: &csph_physics::exact::elastic_plastic::TwoWave,
) -> TwoWaveReport {
    use csph_physics::exact::elastic_plastic::Frame;
    let t = snap.time;
    let half = 0.5 * sol.impact_speed;
    let (ef, pf) = sol.front_positions(t, Frame::CentreOfMass);
    // target particles in x order: (x, velocity, stress)
    let mut tgt: Vec<(f64, f64, f64)> = (0..snap.x.len())
        .filter(|&i| snap.x[i][0] > 0.0)
        .map(|i| (snap.x[i][0], snap.v[i][0], stress[i]))
        .collect();
    tgt.sort_by(|a, b| a.0.total_cmp(&b.0));
    let u0 = -half; // undisturbed target
    let u1 = -half + sol.hel_particle_velocity; // precursor plateau
    let u2 = 0.0; // behind the plastic shock
    // scanning from the far (undisturbed) end towards the impact plane, restricted to the
    // part of the target the exact precursor has reached plus a margin, so a release from the
    // free end (if any) does not count
    let reach = ef * 1.5;
    let scan: Vec<&(f64, f64, f64)> = tgt.iter().rev().filter(|p| p.0 < reach).collect();
    let cross = |level: f64, below_first: bool| -> f64 {
        for w in scan.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (fa, fb) = (a.1 - level, b.1 - level);
            let crossing = if below_first {
                fa <= 0.0 && fb > 0.0
            } else {
                fa >= 0.0 && fb < 0.0
            };
            if crossing {
                return a.0 + (b.0 - a.0) * fa / (fa - fb);
            }
        }
        f64::NAN
    };
    // velocities rise from −V/2 towards 0 going from the undisturbed end to the contact
    let e_meas = cross(0.5 * (u0 + u1), true);
    let p_meas = cross(0.5 * (u1 + u2), true);
    let between = |lo: f64, hi: f64| {
        let (a, b) = (lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo));
        tgt.iter().filter(move |p| p.0 > a && p.0 < b)
    };
    let hel_v = median(between(p_meas, e_meas).map(|p| p.1 - u0).collect());
    let hel_s = median(between(p_meas, e_meas).map(|p| p.2).collect());
    let fin = median(between(0.0, p_meas).map(|p| p.2).collect());
    TwoWaveReport {
        hel_velocity: [hel_v, sol.hel_particle_velocity],
        hel_stress: [hel_s, sol.hel_stress],
        elastic_front: [e_meas, ef],
        plastic_front: [p_meas, pf],
        final_stress: [fin, sol.final_stress],
    }
}

/// Errors against the exact solution.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ValidationReport {
    /// Which exact solution.
    pub kind: String,
    /// Particles inside the window.
    pub n_window: usize,
    /// L1 error of density.
    pub l1_rho: f64,
    /// L1 error of the velocity (1D: u; radial problems: radial velocity; Gresho: v_φ).
    pub l1_v: f64,
    /// L1 error of pressure.
    pub l1_p: f64,
    /// Per-particle L1 error of density (unweighted mean over the window's particles).
    pub l1_rho_particle: f64,
    /// Per-particle L1 error of the velocity.
    pub l1_v_particle: f64,
    /// Per-particle L1 error of pressure.
    pub l1_p_particle: f64,
    /// Hugoniot scenes: mean pressure of the shocked particles in the window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_p: Option<f64>,
    /// Hugoniot scenes: the exact shocked pressure `ρ0 (c0 + s up) up`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exact_p: Option<f64>,
    /// Plate-impact scenes: the two-wave structure measured against the exact one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub two_wave: Option<TwoWaveReport>,
    /// Smallest density and pressure of the whole run's final state (positivity).
    pub min_rho: f64,
    /// Smallest pressure.
    pub min_p: f64,
}

impl fmt::Display for ValidationReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({} particles in window): L1(rho) = {:.4e} (per particle {:.4e}), L1(v) = {:.4e}, L1(p) = {:.4e}",
            self.kind, self.n_window, self.l1_rho, self.l1_rho_particle, self.l1_v, self.l1_p
        )?;
        if let Some(w) = &self.two_wave {
            write!(
                f,
                "; precursor du = {:.2} (exact {:.2}) m/s, sigma_HEL = {:.4e} (exact {:.4e}), fronts {:.4e}/{:.4e} (exact {:.4e}/{:.4e}), final stress {:.4e} (exact {:.4e})",
                w.hel_velocity[0],
                w.hel_velocity[1],
                w.hel_stress[0],
                w.hel_stress[1],
                w.elastic_front[0],
                w.plastic_front[0],
                w.elastic_front[1],
                w.plastic_front[1],
                w.final_stress[0],
                w.final_stress[1]
            )?;
        }
        if let (Some(m), Some(e)) = (self.mean_p, self.exact_p) {
            write!(
                f,
                ", mean p = {m:.5e} vs exact {e:.5e} ({:+.2} %)",
                100.0 * (m / e - 1.0)
            )?;
        }
        Ok(())
    }
}

fn column<'a>(snap: &'a Snapshot, name: &str) -> Result<&'a [f64]> {
    match snap.scalars.iter().find(|(n, _)| n == name) {
        Some((_, v)) => Ok(v),
        None => bail!("snapshot has no field '{name}'"),
    }
}

fn radius_and_radial(snap: &Snapshot, i: usize, center: &[f64]) -> (f64, f64, [f64; 3]) {
    let mut d = [0.0; 3];
    for (a, da) in d.iter_mut().enumerate().take(snap.dim) {
        *da = snap.x[i][a] - center.get(a).copied().unwrap_or(0.0);
    }
    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let vr = if r > 0.0 {
        (0..3).map(|a| snap.v[i][a] * d[a]).sum::<f64>() / r
    } else {
        0.0
    };
    (r, vr, d)
}

/// A scene's Riemann state as the solver's primitive.
fn primitive(q: &crate::scene::schema::PrimitiveState) -> Primitive {
    Primitive {
        rho: q.rho,
        u: q.u,
        p: q.p,
    }
}

/// The shocked state of a linear `Us = c0 + s up` Hugoniot: `(Us, ρ, p)`.
fn hugoniot_state(rho0: f64, c0: f64, s: f64, up: f64) -> (f64, f64, f64) {
    let us = c0 + s * up;
    (us, rho0 * us / (us - up), rho0 * us * up)
}

/// Builds the exact solution a scene declares and evaluates it at `t_end` at a few points,
/// so that parameters it cannot be computed from (a Riemann problem whose star state does
/// not converge, a Hugoniot that does not compress) are a scene error at load time, not a
/// failure after the run. The error says what failed.
pub fn check_solution(ex: &Exact, dim: usize, t_end: f64) -> Result<()> {
    let finite = |q: &Primitive, what: &str| {
        if q.rho.is_finite() && q.u.is_finite() && q.p.is_finite() {
            Ok(())
        } else {
            Err(anyhow::anyhow!(
                "{what} is not finite (rho = {}, u = {}, p = {})",
                q.rho,
                q.u,
                q.p
            ))
        }
    };
    match ex {
        Exact::Riemann {
            gamma,
            left,
            right,
            x0,
            window,
            ..
        } => {
            let solver = ExactRiemann::new(*gamma)?;
            let (l, r) = (primitive(left), primitive(right));
            let mut xs = vec![*x0];
            if let Some([a, b]) = window {
                xs.extend([*a, *b]);
            }
            for q in solver.profile(l, r, *x0, t_end, &xs)? {
                finite(&q, "the solution at t_end")?;
            }
        }
        Exact::Sedov {
            gamma, energy, rho0, ..
        } => {
            Sedov::new(*gamma, dim, *energy, *rho0)?;
        }
        Exact::Noh { gamma, rho0, speed, .. } => {
            Noh::new(*gamma, dim, *rho0, speed.abs())?;
        }
        Exact::Gresho { .. } => {}
        Exact::Hugoniot { rho0, c0, s, up, .. } => {
            let (us, rho_h, ph) = hugoniot_state(*rho0, *c0, *s, *up);
            if !(us > *up && rho_h.is_finite() && ph.is_finite()) {
                bail!(
                    "the shocked state (Us = c0 + s up = {us:e}, rho = {rho_h:e}, p = {ph:e}) is not a \
                     finite compression: it needs c0 + s up > up"
                );
            }
        }
        Exact::PlateImpact {
            rho0,
            c0,
            s,
            gamma0,
            shear_modulus,
            yield_stress,
            impact_speed,
            ..
        } => {
            use csph_physics::exact::elastic_plastic::PlateImpact;
            PlateImpact::new(*rho0, *c0, *s, *gamma0, *shear_modulus, *yield_stress, *impact_speed)?.solve()?;
        }
    }
    Ok(())
}

/// Compares a snapshot with the exact solution `ex` at the snapshot's time.
pub fn compare(ex: &Exact, snap: &Snapshot) -> Result<ValidationReport> {
    let rho = column(snap, "rho")?;
    let p = column(snap, "p")?;
    let m = column(snap, "m")?;
    let t = snap.time;
    let window = ex.window().unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
    let inside = |s: f64| s >= window[0] && s <= window[1];
    // (coordinate used for the window, exact state, velocity of the particle to compare)
    let mut samples: Vec<(usize, Primitive, f64)> = Vec::new();
    let mut hugoniot = None;
    let mut two_wave = None;
    let mut stress_override: Option<Vec<f64>> = None;
    let kind;
    match ex {
        Exact::Riemann {
            gamma, left, right, x0, ..
        } => {
            kind = "riemann";
            let solver = ExactRiemann::new(*gamma)?;
            let (l, r) = (primitive(left), primitive(right));
            let idx: Vec<usize> = (0..snap.x.len()).filter(|&i| inside(snap.x[i][0])).collect();
            let xs: Vec<f64> = idx.iter().map(|&i| snap.x[i][0]).collect();
            let prof = solver.profile(l, r, *x0, t, &xs)?;
            for (k, &i) in idx.iter().enumerate() {
                samples.push((i, prof[k], snap.v[i][0]));
            }
        }
        Exact::Sedov {
            gamma,
            energy,
            rho0,
            center,
            ..
        } => {
            kind = "sedov";
            let s = Sedov::new(*gamma, snap.dim, *energy, *rho0)?;
            for i in 0..snap.x.len() {
                let (r, vr, _) = radius_and_radial(snap, i, center);
                if inside(r) {
                    samples.push((i, s.state(r, t), vr));
                }
            }
        }
        Exact::Noh {
            gamma,
            rho0,
            speed,
            center,
            ..
        } => {
            kind = "noh";
            let s = Noh::new(*gamma, snap.dim, *rho0, speed.abs())?;
            for i in 0..snap.x.len() {
                let (r, vr, _) = radius_and_radial(snap, i, center);
                if inside(r) {
                    samples.push((i, s.state(r, t), vr));
                }
            }
        }
        Exact::Gresho { center, .. } => {
            kind = "gresho";
            for i in 0..snap.x.len() {
                let (r, _, d) = radius_and_radial(snap, i, center);
                if inside(r) {
                    let (vphi, pe) = gresho(r);
                    let v_phi = if r > 0.0 {
                        (-d[1] * snap.v[i][0] + d[0] * snap.v[i][1]) / r
                    } else {
                        0.0
                    };
                    samples.push((
                        i,
                        Primitive {
                            rho: 1.0,
                            u: vphi,
                            p: pe,
                        },
                        v_phi,
                    ));
                }
            }
        }
        Exact::Hugoniot { rho0, c0, s, up, .. } => {
            kind = "hugoniot";
            let (_, rho_h, ph) = hugoniot_state(*rho0, *c0, *s, *up);
            // shocked particles: those in the window that the shock has reached (p above half the jump)
            let mut sum = 0.0;
            let mut vol = 0.0;
            for i in 0..snap.x.len() {
                if inside(snap.x[i][0]) && p[i] > 0.5 * ph {
                    let v = m[i] / rho[i];
                    sum += v * p[i];
                    vol += v;
                    samples.push((
                        i,
                        Primitive {
                            rho: rho_h,
                            u: 0.0,
                            p: ph,
                        },
                        snap.v[i][0],
                    ));
                }
            }
            if vol > 0.0 {
                hugoniot = Some((sum / vol, ph));
            }
        }
        Exact::PlateImpact {
            rho0,
            c0,
            s,
            gamma0,
            shear_modulus,
            yield_stress,
            impact_speed,
            ..
        } => {
            use csph_physics::exact::elastic_plastic::{Frame, PlateImpact};
            kind = "plate_impact";
            let sol =
                PlateImpact::new(*rho0, *c0, *s, *gamma0, *shear_modulus, *yield_stress, *impact_speed)?.solve()?;
            // longitudinal stress p − S_xx = −σ_xx (compression positive)
            let sxx: Vec<f64> = match snap.tensor("stress") {
                Some(st) => st.iter().map(|c| -c[0]).collect(),
                None => bail!("plate_impact needs a solid scene (no stress tensor in the snapshot)"),
            };
            for i in 0..snap.x.len() {
                if inside(snap.x[i][0]) {
                    let ex = sol.sample(snap.x[i][0], t, Frame::CentreOfMass)?;
                    samples.push((
                        i,
                        Primitive {
                            rho: ex.density,
                            u: ex.velocity,
                            p: ex.stress,
                        },
                        snap.v[i][0],
                    ));
                }
            }
            two_wave = Some(measure_two_wave(snap, &sxx, &sol));
            stress_override = Some(sxx);
        }
    }
    let p: &[f64] = stress_override.as_deref().unwrap_or(p);
    let mut acc = [0.0; 3];
    let mut plain = [0.0; 3];
    let mut vol = 0.0;
    for &(i, exact, v) in &samples {
        let w = m[i] / rho[i];
        let err = [(rho[i] - exact.rho).abs(), (v - exact.u).abs(), (p[i] - exact.p).abs()];
        for k in 0..3 {
            acc[k] += w * err[k];
            plain[k] += err[k];
        }
        vol += w;
    }
    let norm = if vol > 0.0 { 1.0 / vol } else { f64::NAN };
    let per = if samples.is_empty() {
        f64::NAN
    } else {
        1.0 / samples.len() as f64
    };
    Ok(ValidationReport {
        kind: kind.into(),
        n_window: samples.len(),
        l1_rho: acc[0] * norm,
        l1_v: acc[1] * norm,
        l1_p: acc[2] * norm,
        l1_rho_particle: plain[0] * per,
        l1_v_particle: plain[1] * per,
        l1_p_particle: plain[2] * per,
        mean_p: hugoniot.map(|h| h.0),
        exact_p: hugoniot.map(|h| h.1),
        two_wave,
        min_rho: rho.iter().cloned().fold(f64::INFINITY, f64::min),
        min_p: p.iter().cloned().fold(f64::INFINITY, f64::min),
    })
}
