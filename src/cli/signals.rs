//! SIGINT, SIGTERM and SIGHUP end a run cleanly. The handler only records which signal came;
//! the run polls the flag between grains (or updates), writes its checkpoint or closes its
//! recording, and the command exits with 128 + the signal's number (130, 143, 129), the code a
//! shell reports for a process the signal killed. Slurm sends SIGTERM at a job's time limit and
//! a closed terminal sends SIGHUP: both must leave a run that `--resume` can continue.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
/// The flag of a run that does not catch signals: never set.
static NEVER: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only atomic stores: async-signal-safe.
    SIGNAL.store(sig, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

/// Catch SIGINT, SIGTERM and SIGHUP from now on; the returned flag is set when one arrives.
pub fn catch() -> &'static AtomicBool {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: a zeroed sigaction with an empty mask and a handler that only stores to
        // atomics is a valid disposition for these signals.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = libc::SA_RESTART;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
    &STOP
}

/// [`catch`] when `enabled`; otherwise the signals keep their default meaning (they end the
/// process at once) and the flag is never set.
pub fn catch_if(enabled: bool) -> &'static AtomicBool {
    if enabled { catch() } else { &NEVER }
}

/// The signal that stopped the run, if one did.
pub fn caught() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// A signal's name for messages.
pub fn name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

/// The exit code of a run stopped by `sig`: 128 + its number.
pub fn exit_code(sig: i32) -> std::process::ExitCode {
    std::process::ExitCode::from((128 + sig).clamp(0, 255) as u8)
}
