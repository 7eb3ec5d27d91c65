//! SIGTERM / SIGINT for a batch run (tokio's signal handling on a thread of its own): the first
//! signal sets a stop flag, so the run starts no further scan, lets the ones in flight finish
//! and writes its summary — what `scancel`, a Kubernetes pod deletion (SIGTERM, then SIGKILL
//! after the grace period) or Ctrl-C expect; a second signal exits at once (status 130), and
//! the next run of the shard clears what was left ([`super::leftovers`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The signal handlers could not be installed.
#[derive(Debug, thiserror::Error)]
pub enum StopSignalError {
    /// The tokio runtime, a handler or its thread could not be created.
    #[error("cannot install the SIGTERM/SIGINT handlers: {0}")]
    Install(#[source] std::io::Error),
}

/// Installs the handlers and returns the flag the first signal sets. The handlers stay for the
/// life of the process.
pub fn install() -> Result<Arc<AtomicBool>, StopSignalError> {
    let stop = Arc::new(AtomicBool::new(false));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(StopSignalError::Install)?;
    // Installed before returning, so no early signal kills the process.
    let (mut term, mut int) = rt
        .block_on(async {
            use tokio::signal::unix::{signal, SignalKind};
            Ok::<_, std::io::Error>((signal(SignalKind::terminate())?, signal(SignalKind::interrupt())?))
        })
        .map_err(StopSignalError::Install)?;
    let flag = Arc::clone(&stop);
    std::thread::Builder::new()
        .name("rigsynth-signals".into())
        .spawn(move || {
            rt.block_on(async move {
                loop {
                    let name = tokio::select! {
                        _ = term.recv() => "SIGTERM",
                        _ = int.recv() => "SIGINT",
                    };
                    if flag.swap(true, Ordering::SeqCst) {
                        tracing::error!("{name} again: stopping now");
                        std::process::exit(130);
                    }
                    tracing::warn!("{name}: starting no further scan; the ones in flight finish (a second signal stops at once)");
                }
            });
        })
        .map_err(StopSignalError::Install)?;
    Ok(stop)
}
