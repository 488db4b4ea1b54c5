//! The time-step schedule of the single-cell loop: `dt = max_dt → step → (snapshot?)` until
//! `t_end`, with steps shortened to land on `t_end` and on every snapshot time. The rules are
//! the runtime's ([`csph_runtime::timeline`]), which its coordinator applies to the cells'
//! global minimum, so both drivers take the same steps.

pub use csph_runtime::timeline::Schedule;
