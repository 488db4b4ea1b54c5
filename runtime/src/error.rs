//! The runtime's typed errors: a cell's failed step ([`StepFailure`], what went wrong in
//! [`FailureKind`]), the writer's ([`WriterError`]), a checkpoint file's
//! ([`CheckpointError`]) and the MPI layer's ([`MpiError`]).
//!
//! Each Display says the whole story in one line, causes included (a cell's failure crosses
//! the ranks as that text, [`crate::message::Message::Failed`]); none of them has a
//! [`std::error::Error::source`], so that an `anyhow` chain printed with `{:#}` does not say
//! a cause twice.

use std::path::PathBuf;

use csph_physics::PhysicsError;
use thiserror::Error;

use crate::transport::TransportError;

/// A cell's step that failed: where, and what went wrong. Displayed as
/// `step S, cell C: <kind>`; a physics error's text names the particle as well.
#[derive(Debug, Error)]
#[error("step {step}, cell {cell}: {kind}")]
pub struct StepFailure {
    /// The step the cell was taking (or the last one it took, while it awaited a command).
    pub step: u64,
    /// The cell.
    pub cell: usize,
    /// The global id of the particle to blame, where one is.
    pub particle: Option<u64>,
    /// What went wrong.
    pub kind: FailureKind,
}

impl StepFailure {
    /// A failure of cell `cell` at step `step`; the particle to blame is the physics error's.
    pub fn new(step: u64, cell: usize, kind: FailureKind) -> Self {
        let particle = match &kind {
            FailureKind::Physics { error, .. } => particle_of(error),
            _ => None,
        };
        StepFailure {
            step,
            cell,
            particle,
            kind,
        }
    }

    /// True when this cell stopped because of a failure elsewhere (the run was aborted): the
    /// root cause of a failed run is another error.
    pub fn is_consequence(&self) -> bool {
        self.kind.is_consequence()
    }
}

/// The particle a physics error blames, where it names one.
fn particle_of(e: &PhysicsError) -> Option<u64> {
    match e {
        PhysicsError::BadParticle { id, .. } | PhysicsError::TimeStepCollapse { id, .. } => Some(*id),
        PhysicsError::Neighbour { .. } | PhysicsError::Config(_) => None,
    }
}

/// What went wrong in a cell's step.
#[derive(Debug, Error)]
pub enum FailureKind {
    /// A physics phase of the stepper failed.
    #[error("{phase}: {error}")]
    Physics {
        /// The phase (`state`, `state after kick`, `rebuild`, `halo pairs`).
        phase: &'static str,
        /// The stepper's error (it names the particle).
        error: PhysicsError,
    },
    /// The fault injected for the tests of the failure paths (`CSPH_INJECT_FAULT=fail:…`).
    #[error("injected fault")]
    Injected,
    /// The run was aborted because of a failure elsewhere (`why`, its text).
    #[error("stopped: {why}")]
    Stopped {
        /// The root cause, as the coordinator relayed it.
        why: String,
    },
    /// The cell's channel closed: every endpoint that could send to it has gone.
    #[error("every sender has stopped")]
    Disconnected,
    /// A message could not be sent (or sized for the emulated network).
    #[error("{0}")]
    Transport(TransportError),
    /// A message other than the one the protocol has next.
    #[error("expected {0}")]
    Unexpected(&'static str),
    /// A halo (`what`: its state or its gradients) from a cell on none of this cell's links.
    #[error("{what} from {from} on no link")]
    HaloOffLink {
        /// `halo` or `gradients`.
        what: &'static str,
        /// The sending cell.
        from: usize,
    },
    /// A halo state refresh of another size than the halo it refreshes.
    #[error("halo refresh from {from} has {got} particles, expected {expected}")]
    HaloRefreshSize {
        /// The sending cell.
        from: usize,
        /// Particles in the refresh.
        got: usize,
        /// Particles in the halo.
        expected: usize,
    },
    /// A gradient halo whose columns (density gradients, correction matrices, deformation
    /// gradients) do not match the halo.
    #[error("gradient halo from {from} has {}/{}/{} entries, expected {expected}", got[0], got[1], got[2])]
    GradientHaloSize {
        /// The sending cell.
        from: usize,
        /// Entries per column.
        got: [usize; 3],
        /// Particles in the halo.
        expected: usize,
    },
    /// Links passed down the tree for a cell outside this cell's subtree.
    #[error("links of cell {0}, not in its subtree")]
    ForeignLinks(u32),
    /// The links of a rebuild did not include this cell's own.
    #[error("no links for this cell")]
    NoLinks,
    /// The links came with another number of peer smoothing lengths.
    #[error("{peer_h} peer smoothing lengths for {links} links")]
    PeerBounds {
        /// Peer smoothing lengths.
        peer_h: usize,
        /// Links.
        links: usize,
    },
    /// A particle's new cell is on none of the links (`index`: its place in the cell).
    #[error("particle {index} goes to cell {to} (image offset {offset:?}) on no link")]
    OffLink {
        /// The particle's index in the cell's store before the leavers left.
        index: usize,
        /// Its new cell.
        to: usize,
        /// The image offset of that cell.
        offset: Vec<f64>,
    },
    /// Migrants from other cells than the links name.
    #[error("migrants from cells {from:?}, expected from {expected:?}")]
    Migrants {
        /// The cells the migrants came from.
        from: Vec<usize>,
        /// The cells the links name.
        expected: Vec<u32>,
    },
    /// The drawn migration targets do not match the particles.
    #[error("{targets} migration targets for {particles} particles")]
    Targets {
        /// Targets.
        targets: usize,
        /// Particles.
        particles: usize,
    },
    /// A rebuild command without (enough) generators.
    #[error("a rebuild without generators")]
    NoGenerators,
    /// A redo of a step whose state was not kept.
    #[error("asked to redo a step whose state was not kept")]
    NoRedoState,
    /// Messages still stashed when the cell moves to another rank.
    #[error("{0} messages pending when moving to another rank")]
    PendingOnMove(usize),
    /// The cell moved to another rank but has no pool to leave its receiver in.
    #[error("moved without a pool")]
    NoPool,
}

impl FailureKind {
    /// True for a cell stopped because of a failure elsewhere (see
    /// [`StepFailure::is_consequence`]).
    pub fn is_consequence(&self) -> bool {
        matches!(self, FailureKind::Stopped { .. })
    }
}

/// A checkpoint file that cannot be read or written; each names the file.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// The file cannot be read.
    #[error("{}: cannot read the checkpoint: {io}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        io: std::io::Error,
    },
    /// The file does not open with a checkpoint header.
    #[error("{}: not a csph checkpoint: {why}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong, in words.
        why: String,
    },
    /// A checkpoint of another format version.
    #[error("{}: checkpoint version {found} (this build reads {})", path.display(), crate::PROTOCOL_VERSION)]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// The body does not decode (another dimension, or a damaged file).
    #[error("{}: not a readable csph checkpoint of dimension {dim}: {why}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The dimension it was read for.
        dim: usize,
        /// What is wrong, in words.
        why: String,
    },
    /// The checkpoint cannot be encoded.
    #[error("checkpoint encoding: {0}")]
    Encode(bincode::error::EncodeError),
    /// Writing the file failed (the atomic write's error, which names the file).
    #[error("{0}")]
    Write(crate::output::WriteError),
}

/// What stopped the writer from recording the run.
#[derive(Debug, Error)]
pub enum WriterError {
    /// The sink failed to write snapshot `index`.
    #[error("snapshot {index}: {why}")]
    Snapshot {
        /// The snapshot.
        index: usize,
        /// The sink's error.
        why: String,
    },
    /// The sink failed to record a row of probe `probe`.
    #[error("probe {probe}: {why}")]
    Probe {
        /// The probe.
        probe: u32,
        /// The sink's error.
        why: String,
    },
    /// A checkpoint could not be written.
    #[error("{0}")]
    Checkpoint(CheckpointError),
    /// The sink failed as the writer stopped.
    #[error("{0}")]
    Finish(String),
    /// The run was aborted (`0`: why).
    #[error("{0}")]
    Aborted(String),
}

/// The MPI layer failed, or the ranks disagree.
#[derive(Debug, Error)]
pub enum MpiError {
    /// The progress thread could not be started.
    #[error("cannot start the MPI progress thread: {0}")]
    Thread(std::io::Error),
    /// The progress thread died while initialising MPI.
    #[error("the MPI progress thread died during MPI_Init")]
    InitDied,
    /// MPI cannot be initialised (or already was).
    #[error("MPI is already initialised or cannot be initialised")]
    Init,
    /// The channel to the progress thread is poisoned.
    #[error("MPI request channel poisoned")]
    Poisoned,
    /// The progress thread has stopped.
    #[error("the MPI progress thread has stopped")]
    Stopped,
    /// An `MPI_Allgather` failed.
    #[error("MPI_Allgather failed")]
    AllGather,
    /// The ranks' fingerprints of `what` differ.
    #[error(
        "{what} differs between ranks: ranks {differ:?} do not match rank 0 (fingerprints {}); every rank must run the same scene, overrides and flags",
        hex_list(fingerprints)
    )]
    Mismatch {
        /// What was compared.
        what: String,
        /// The ranks that differ from rank 0.
        differ: Vec<usize>,
        /// Every rank's fingerprint.
        fingerprints: Vec<u64>,
    },
    /// The progress thread stopped in the final barrier.
    #[error("the MPI progress thread stopped in the final barrier")]
    BarrierStopped,
    /// Sends to other ranks did not complete in time.
    #[error("{count} messages to other ranks never completed within {timeout_s:.0} s (a rank has stopped?)")]
    SendsIncomplete {
        /// Sends still in flight.
        count: usize,
        /// The time allowed.
        timeout_s: f64,
    },
    /// The other ranks did not reach the final barrier in time.
    #[error("the other ranks did not reach the end of the run within {timeout_s:.0} s")]
    BarrierTimeout {
        /// The time allowed.
        timeout_s: f64,
    },
    /// An incoming message shorter than its header.
    #[error("a {0}-byte message is too short for its header")]
    ShortMessage(usize),
    /// An incoming message that does not decode.
    #[error("cannot decode a message from endpoint {from} to {to}: {why}")]
    Decode {
        /// The sending endpoint.
        from: usize,
        /// The receiving endpoint.
        to: usize,
        /// The decoder's error.
        why: String,
    },
    /// An incoming message for an endpoint that does not exist.
    #[error("a message for endpoint {to}, but there are {n}")]
    NoEndpoint {
        /// The endpoint.
        to: usize,
        /// Endpoints.
        n: usize,
    },
    /// The host channel is missing.
    #[error("no host channel")]
    NoHostChannel,
}

/// Fingerprints in hexadecimal, comma-separated.
fn hex_list(v: &[u64]) -> String {
    v.iter().map(|h| format!("{h:016x}")).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_physics_failure_names_its_step_cell_and_particle() {
        let error = PhysicsError::BadParticle {
            id: 17,
            step: 8,
            what: "density -1".into(),
        };
        let f = StepFailure::new(8, 3, FailureKind::Physics { phase: "state", error });
        assert_eq!(f.particle, Some(17));
        assert_eq!(
            f.to_string(),
            "step 8, cell 3: state: particle 17 at step 8: density -1"
        );
        assert!(!f.is_consequence());
        assert!(std::error::Error::source(&f).is_none(), "the text says it all");
    }

    #[test]
    fn a_cell_stopped_by_another_failure_is_a_consequence() {
        let cause = StepFailure::new(5, 3, FailureKind::Injected);
        assert_eq!(cause.to_string(), "step 5, cell 3: injected fault");
        let stopped = StepFailure::new(5, 0, FailureKind::Stopped { why: cause.to_string() });
        assert!(stopped.is_consequence() && !cause.is_consequence());
        assert_eq!(stopped.particle, None);
        assert_eq!(
            stopped.to_string(),
            "step 5, cell 0: stopped: step 5, cell 3: injected fault"
        );
    }

    #[test]
    fn a_fingerprint_mismatch_lists_the_ranks_and_fingerprints() {
        let e = MpiError::Mismatch {
            what: "the scene".into(),
            differ: vec![1],
            fingerprints: vec![0xab, 0xcd],
        };
        assert_eq!(
            e.to_string(),
            "the scene differs between ranks: ranks [1] do not match rank 0 (fingerprints \
             00000000000000ab, 00000000000000cd); every rank must run the same scene, overrides and flags"
        );
    }
}

/// The coordinator stopped the run: a cell's failure it relayed, or one of its own.
#[derive(Debug, Error)]
pub enum CoordinatorError {
    /// A cell failed; its [`StepFailure`] (step, cell, particle), as the cell sent it.
    #[error("{0}")]
    CellFailed(String),
    /// Every cell stopped before the step's reports were in.
    #[error("coordinator: every cell has stopped")]
    AllStopped,
    /// A message could not be sent.
    #[error("coordinator: {0}")]
    Transport(#[from] crate::transport::TransportError),
    /// The reports of a step (the early ones with a pipelined time step) do not come from
    /// every cell once.
    #[error("step {step}: the {}reports do not cover every cell once", if *early { "early " } else { "" })]
    IncompleteReports {
        /// The step.
        step: u64,
        /// Whether these were the early reports.
        early: bool,
    },
    /// A cell has no path in the combining tree (an inconsistent tree: a bug).
    #[error("coordinator: cell {cell} is not in the tree")]
    NotInTree {
        /// The cell.
        cell: usize,
    },
    /// A cell reported no smoothing length for a rebuild.
    #[error("coordinator: no smoothing length reported by cell {cell}")]
    NoSmoothingLength {
        /// The cell.
        cell: usize,
    },
    /// The time step collapsed (NaN, or below `1e-14 t_end`).
    #[error("time step collapsed to {dt:e} at step {step}, t = {t:e} (cell {cell})")]
    Collapsed {
        /// The step size.
        dt: f64,
        /// The step.
        step: u64,
        /// The time.
        t: f64,
        /// The cell whose candidate set it.
        cell: usize,
    },
}
