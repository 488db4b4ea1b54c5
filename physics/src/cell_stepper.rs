//! A [`Stepper`] behind one object-safe interface.
//!
//! A runtime holds one stepper per cell and drives it phase by phase. Were its actors generic
//! over the kernel and the pair scheme, their code (the async state machines, the messages,
//! the emulator's bookkeeping) would be compiled once per model set: 3 kernels × 9 schemes
//! × 3 dimensions. Behind [`CellStepper`] it is compiled once per dimension. Each call is one
//! phase over a whole cell (a pair loop, a sort, a kick), so the virtual call is nothing next
//! to the work; the pair loops inside stay monomorphised for the scene's models.

use crate::Vector;
use crate::boundary::{Domain, Wall};
use crate::error::PhysicsError;
use crate::halo::Halo;
use crate::kernel::Kernel;
use crate::scheme::PairScheme;
use crate::stepper::{BuildState, Stepper, StepperConfig, StepperStats};
use crate::store::Particles;
use nalgebra::Matrix3;

/// The stepper operations a runtime cell uses; each forwards to the [`Stepper`] method of
/// the same name (see there for what it does).
#[allow(missing_docs)]
pub trait CellStepper<const D: usize>: Send {
    fn stats(&self) -> &StepperStats;
    fn stats_mut(&mut self) -> &mut StepperStats;
    /// Particles failed so far ([`Stepper::failures`]).
    fn failures(&self) -> u64;
    fn set_failures(&mut self, n: u64);
    fn domain(&self) -> &Domain<D>;
    fn domain_mut(&mut self) -> &mut Domain<D>;
    fn walls(&self) -> &[Wall];
    /// [`Stepper::set_time`]: the clock the moving walls follow.
    fn set_time(&mut self, t: f64);
    fn config(&self) -> &StepperConfig;
    /// [`Stepper::self_images`].
    fn self_images(&self) -> bool;
    fn set_self_images(&mut self, on: bool);
    /// [`Stepper::frame_from_particles`].
    fn set_frame_from_particles(&mut self, on: bool);
    fn reach_factor(&self) -> f64;
    fn needs_prepass(&self) -> bool;
    fn invalidate(&mut self);
    fn build_state(&self) -> BuildState<D>;
    fn restore(&mut self, p: &Particles<D>, s: &BuildState<D>) -> Result<(), PhysicsError>;
    fn initialise(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError>;
    fn update_state(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError>;
    fn kick_drift(&mut self, p: &mut Particles<D>, dt: f64);
    fn kick(&mut self, p: &mut Particles<D>, dt: f64);
    fn max_dt(&self, p: &Particles<D>) -> (f64, usize);
    fn h_max_within(&self, p: &Particles<D>, dt: f64) -> f64;
    fn rebuild(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError>;
    fn rebuild_start(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError>;
    fn rebuild_finish(&mut self, p: &mut Particles<D>, n_old: usize) -> Result<(), PhysicsError>;
    fn halo_pairs(&self, p: &Particles<D>, halo: &Halo<D>, out: &mut Vec<[u32; 2]>) -> Result<(), PhysicsError>;
    fn pairs(&self) -> &[[u32; 2]];
    fn stale_frames(&self, p: &Particles<D>) -> u8;
    fn rebuild_frames_within(&self, p: &Particles<D>, dt: f64) -> u8;
    fn rebuild_frames_within_fresh(&self, p: &Particles<D>, dt: f64) -> u8;
    fn rebuild_frames_two_ahead(&self, p: &Particles<D>, dt: f64, fresh: bool) -> u8;
    fn set_frame_velocity(&mut self, v: Vector<D>);
    fn gradients_local(&mut self, p: &mut Particles<D>);
    fn gradients_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]);
    fn finish_gradients(&mut self, p: &mut Particles<D>);
    fn forces_local(&mut self, p: &mut Particles<D>);
    fn forces_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]);
    fn finish_forces(&mut self, p: &mut Particles<D>);
    fn half_step(&self) -> (&[Vector<D>], &[f64], &[f64]);
    fn set_half_step(&mut self, v: Vec<Vector<D>>, rho: Vec<f64>, e: Vec<f64>);
    fn take_half_step(&mut self) -> (Vec<Vector<D>>, Vec<f64>, Vec<f64>);
    fn solid_half_step(&self) -> &[Matrix3<f64>];
    fn set_solid_half_step(&mut self, s: Vec<Matrix3<f64>>);
    fn take_solid_half_step(&mut self) -> Vec<Matrix3<f64>>;
}

/// A cell's stepper, its models chosen at run time.
pub type BoxedStepper<const D: usize> = Box<dyn CellStepper<D>>;

impl<const D: usize, K, S> CellStepper<D> for Stepper<D, K, S>
where
    K: Kernel + Send,
    S: PairScheme<D> + Send,
{
    fn stats(&self) -> &StepperStats {
        &self.stats
    }
    fn stats_mut(&mut self) -> &mut StepperStats {
        &mut self.stats
    }
    fn failures(&self) -> u64 {
        self.failures
    }
    fn set_failures(&mut self, n: u64) {
        self.failures = n;
    }
    fn domain(&self) -> &Domain<D> {
        &self.domain
    }
    fn domain_mut(&mut self) -> &mut Domain<D> {
        &mut self.domain
    }
    fn walls(&self) -> &[Wall] {
        &self.walls
    }
    fn set_time(&mut self, t: f64) {
        Stepper::set_time(self, t)
    }
    fn config(&self) -> &StepperConfig {
        &self.config
    }
    fn self_images(&self) -> bool {
        self.self_images
    }
    fn set_self_images(&mut self, on: bool) {
        self.self_images = on;
    }
    fn set_frame_from_particles(&mut self, on: bool) {
        self.frame_from_particles = on;
    }
    fn reach_factor(&self) -> f64 {
        Stepper::reach_factor(self)
    }
    fn needs_prepass(&self) -> bool {
        Stepper::needs_prepass(self)
    }
    fn invalidate(&mut self) {
        Stepper::invalidate(self)
    }
    fn build_state(&self) -> BuildState<D> {
        Stepper::build_state(self)
    }
    fn restore(&mut self, p: &Particles<D>, s: &BuildState<D>) -> Result<(), PhysicsError> {
        Stepper::restore(self, p, s)
    }
    fn initialise(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        Stepper::initialise(self, p)
    }
    fn update_state(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        Stepper::update_state(self, p)
    }
    fn kick_drift(&mut self, p: &mut Particles<D>, dt: f64) {
        Stepper::kick_drift(self, p, dt)
    }
    fn kick(&mut self, p: &mut Particles<D>, dt: f64) {
        Stepper::kick(self, p, dt)
    }
    fn max_dt(&self, p: &Particles<D>) -> (f64, usize) {
        Stepper::max_dt(self, p)
    }
    fn h_max_within(&self, p: &Particles<D>, dt: f64) -> f64 {
        Stepper::h_max_within(self, p, dt)
    }
    fn rebuild(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        Stepper::rebuild(self, p)
    }
    fn rebuild_start(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        Stepper::rebuild_start(self, p)
    }
    fn rebuild_finish(&mut self, p: &mut Particles<D>, n_old: usize) -> Result<(), PhysicsError> {
        Stepper::rebuild_finish(self, p, n_old)
    }
    fn halo_pairs(&self, p: &Particles<D>, halo: &Halo<D>, out: &mut Vec<[u32; 2]>) -> Result<(), PhysicsError> {
        Stepper::halo_pairs(self, p, halo, out)
    }
    fn pairs(&self) -> &[[u32; 2]] {
        Stepper::pairs(self)
    }
    fn stale_frames(&self, p: &Particles<D>) -> u8 {
        Stepper::stale_frames(self, p)
    }
    fn rebuild_frames_within(&self, p: &Particles<D>, dt: f64) -> u8 {
        Stepper::rebuild_frames_within(self, p, dt)
    }
    fn rebuild_frames_within_fresh(&self, p: &Particles<D>, dt: f64) -> u8 {
        Stepper::rebuild_frames_within_fresh(self, p, dt)
    }
    fn rebuild_frames_two_ahead(&self, p: &Particles<D>, dt: f64, fresh: bool) -> u8 {
        Stepper::rebuild_frames_two_ahead(self, p, dt, fresh)
    }
    fn set_frame_velocity(&mut self, v: Vector<D>) {
        Stepper::set_frame_velocity(self, v)
    }
    fn gradients_local(&mut self, p: &mut Particles<D>) {
        Stepper::gradients_local(self, p)
    }
    fn gradients_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]) {
        Stepper::gradients_external(self, p, halo, pairs)
    }
    fn finish_gradients(&mut self, p: &mut Particles<D>) {
        Stepper::finish_gradients(self, p)
    }
    fn forces_local(&mut self, p: &mut Particles<D>) {
        Stepper::forces_local(self, p)
    }
    fn forces_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]) {
        Stepper::forces_external(self, p, halo, pairs)
    }
    fn finish_forces(&mut self, p: &mut Particles<D>) {
        Stepper::finish_forces(self, p)
    }
    fn half_step(&self) -> (&[Vector<D>], &[f64], &[f64]) {
        Stepper::half_step(self)
    }
    fn set_half_step(&mut self, v: Vec<Vector<D>>, rho: Vec<f64>, e: Vec<f64>) {
        Stepper::set_half_step(self, v, rho, e)
    }
    fn take_half_step(&mut self) -> (Vec<Vector<D>>, Vec<f64>, Vec<f64>) {
        Stepper::take_half_step(self)
    }
    fn solid_half_step(&self) -> &[Matrix3<f64>] {
        Stepper::solid_half_step(self)
    }
    fn set_solid_half_step(&mut self, s: Vec<Matrix3<f64>>) {
        Stepper::set_solid_half_step(self, s)
    }
    fn take_solid_half_step(&mut self) -> Vec<Matrix3<f64>> {
        Stepper::take_solid_half_step(self)
    }
}
