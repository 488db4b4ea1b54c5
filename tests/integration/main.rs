//! The integration tests, as one test binary (`cargo test --test integration`; one module
//! by name: `cargo test --test integration runtime_pipelined::`).
//!
//! One binary instead of one per file: every file drives the whole stack (scene, physics,
//! runtime), whose code is generic over the dimension, and an optimised test crate compiles
//! its own copy of every generic function it reaches (about 550 MB per binary with full
//! debug info). Measured on a fresh clone, CI took as long after the merge as before
//! (1358 s against 1318 s), so those copies were not where CI's time goes.
//!
//! `tests/runtime_overlap.rs` stays a binary of its own: it measures wall-clock overlap
//! with both cores and must not share them with the other tests. `tests/mpi_ranks.rs` is
//! the MPI feature's (`cargo test --features mpi --test mpi_ranks`).

mod common;

mod batch_jobs;
mod cli_errors;
mod cluster_runs;
mod physics_shocks;
mod physics_validation;
mod runtime_checkpoint;
mod runtime_domain_placement;
mod runtime_emulation;
mod runtime_exchange;
mod runtime_invariance;
mod runtime_pipelined;
mod runtime_probes;
mod solid_damage;
mod solid_fracture;
mod solid_validation;
