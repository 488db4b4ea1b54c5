//! Faults injected for the tests of the failure paths: `CSPH_INJECT_FAULT=fail:CELL:STEP`
//! makes cell CELL fail at step STEP as a physics error would; `die:CELL:STEP` ends the
//! whole process there at once (a rank that dies); `stale:CELL:STEP` makes cell CELL report
//! its pair list stale after the drift of step STEP (pipelined time step), so that the step
//! is redone; `stall:CELL:STEP` stops the whole process there (SIGSTOP: a rank that hangs
//! without dying, for the MPI watchdog). Unset or malformed: no fault.

use super::Cell;
use crate::error::{FailureKind, StepFailure};
use crate::transport::Transport;

/// The fault `CSPH_INJECT_FAULT` asks for.
struct Fault {
    die: bool,
    stale: bool,
    stall: bool,
    cell: usize,
    step: u64,
}

fn injected_fault() -> Option<&'static Fault> {
    static FAULT: std::sync::OnceLock<Option<Fault>> = std::sync::OnceLock::new();
    FAULT
        .get_or_init(|| {
            let v = std::env::var("CSPH_INJECT_FAULT").ok()?;
            let mut it = v.split(':');
            let (die, stale, stall) = match it.next()? {
                "fail" => (false, false, false),
                "die" => (true, false, false),
                "stale" => (false, true, false),
                "stall" => (false, false, true),
                _ => return None,
            };
            let cell = it.next()?.parse().ok()?;
            let step = it.next()?.parse().ok()?;
            Some(Fault {
                die,
                stale,
                stall,
                cell,
                step,
            })
        })
        .as_ref()
}

/// True when cell `cell` is to report its pair list stale at step `step`.
pub(super) fn injected_stale(cell: usize, step: u64) -> bool {
    injected_fault().is_some_and(|f| f.stale && f.cell == cell && f.step == step)
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// The injected failure of this cell at step `step`, if one is due: an error, or the end
    /// of the process.
    pub(super) fn inject_fault(&self, step: u64) -> Result<(), StepFailure> {
        if let Some(f) = injected_fault()
            && !f.stale
            && f.cell == self.id
            && f.step == step
        {
            if f.die {
                eprintln!("cell {}: injected fault: the process dies at step {step}", self.id);
                std::process::exit(9);
            }
            if f.stall {
                eprintln!("cell {}: injected fault: the process stops at step {step}", self.id);
                // SAFETY: raise only sends a signal to this process
                unsafe { libc::raise(libc::SIGSTOP) };
                return Ok(());
            }
            return Err(StepFailure::new(step, self.id, FailureKind::Injected));
        }
        Ok(())
    }
}
