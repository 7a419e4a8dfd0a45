//! Ctrl-C: during training it stops the run at the end of the current iteration with a
//! checkpoint (so `--resume` continues bit-identically); anywhere else, or at a second
//! Ctrl-C, it exits at once with status 130, as an uncaught SIGINT would.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

static REQUESTS: AtomicUsize = AtomicUsize::new(0);
static TRAINING: AtomicBool = AtomicBool::new(false);

/// The exit status of an interrupted command (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;

/// Installs the handler (once per process; later calls do nothing).
pub fn install() {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        let handler = || {
            let n = REQUESTS.fetch_add(1, Ordering::SeqCst) + 1;
            if n >= 2 || !TRAINING.load(Ordering::SeqCst) {
                std::process::exit(i32::from(EXIT_INTERRUPTED));
            }
            eprintln!(
                "\ninterrupted: finishing this iteration and writing a checkpoint (Ctrl-C again to quit at once)"
            );
        };
        // Without a handler (an unusual terminal) Ctrl-C still ends the process, only without
        // the checkpoint, so a failure to install is not an error.
        let _ = ctrlc::set_handler(handler);
    });
}

/// Whether Ctrl-C was pressed.
pub fn requested() -> bool {
    REQUESTS.load(Ordering::SeqCst) > 0
}

/// Marks the span in which Ctrl-C asks for a checkpoint instead of exiting; dropped at the
/// end of training.
pub struct TrainingSpan(());

impl TrainingSpan {
    /// Enters the span (and installs the handler).
    pub fn enter() -> TrainingSpan {
        install();
        TRAINING.store(true, Ordering::SeqCst);
        TrainingSpan(())
    }
}

impl Drop for TrainingSpan {
    fn drop(&mut self) {
        TRAINING.store(false, Ordering::SeqCst);
    }
}
