//! Faults injected for the tests of the failure paths: `CSPH_INJECT_FAULT=fail:CELL:STEP`
//! makes cell CELL fail at step STEP as a physics error would; `die:CELL:STEP` ends the
//! whole process there at once (a rank that dies); `stale:CELL:STEP` makes cell CELL report
//! its pair list stale after the drift of step STEP (pipelined time step), so that the step
//! is redone; `stall:CELL:STEP` stops the whole process there (SIGSTOP: a rank that hangs
//! without dying, for the MPI watchdog). Unset or malformed: no fault.

use super::Cell;
use crate::error::{FailureKind, StepFailure};
use crate::transport::Transport;

/// What an injected fault does.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Fail,
    Die,
    Stale,
    Stall,
}

/// The fault `CSPH_INJECT_FAULT` asks for.
struct Fault {
    kind: Kind,
    cell: usize,
    step: u64,
}

fn injected_fault() -> Option<&'static Fault> {
    static FAULT: std::sync::OnceLock<Option<Fault>> = std::sync::OnceLock::new();
    FAULT
        .get_or_init(|| {
            let v = std::env::var("CSPH_INJECT_FAULT").ok()?;
            let mut it = v.split(':');
            let kind = match it.next()? {
                "fail" => Kind::Fail,
                "die" => Kind::Die,
                "stale" => Kind::Stale,
                "stall" => Kind::Stall,
                _ => return None,
            };
            let cell = it.next()?.parse().ok()?;
            let step = it.next()?.parse().ok()?;
            Some(Fault { kind, cell, step })
        })
        .as_ref()
}

/// True when cell `cell` is to report its pair list stale at step `step`.
pub(super) fn injected_stale(cell: usize, step: u64) -> bool {
    injected_fault().is_some_and(|f| f.kind == Kind::Stale && f.cell == cell && f.step == step)
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// The injected failure of this cell at step `step`, if one is due: an error, or the end
    /// of the process.
    pub(super) fn inject_fault(&self, step: u64) -> Result<(), StepFailure> {
        let Some(f) = injected_fault().filter(|f| f.cell == self.id && f.step == step) else {
            return Ok(());
        };
        match f.kind {
            Kind::Fail => Err(StepFailure::new(step, self.id, FailureKind::Injected)),
            Kind::Die => {
                eprintln!("cell {}: injected fault: the process dies at step {step}", self.id);
                std::process::exit(9);
            }
            Kind::Stall => {
                eprintln!("cell {}: injected fault: the process stops at step {step}", self.id);
                // SAFETY: raise only sends a signal to this process
                unsafe { libc::raise(libc::SIGSTOP) };
                Ok(())
            }
            Kind::Stale => Ok(()),
        }
    }
}
