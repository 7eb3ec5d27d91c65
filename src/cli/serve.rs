//! `rigsynth serve OUT`: the review page of an output folder (a `batch` output, or a daemon's
//! `out/`) on a local address until SIGINT/SIGTERM: every cache with its preview, QC figures
//! and 3D viewer, and the failures the batch summaries report. Read-only; only the files the
//! caches' manifests list are served.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use clap::Args;
use rigsynth::daemon::server::Server;
use rigsynth::daemon::status::Status;
use rigsynth::pipeline::stages::StageLoad;
use rigsynth::review::Site;

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The output folder (caches in sub-folders).
    pub out: PathBuf,
    /// Address to serve on (host:port; port 0 picks a free one). Loopback by default: the page
    /// has no authentication.
    #[arg(long, default_value = "127.0.0.1:9480")]
    pub listen: String,
}

pub fn run(a: ServeArgs) -> anyhow::Result<bool> {
    if !a.out.is_dir() {
        anyhow::bail!("{}: not a folder (the output folder of batch or watch)", a.out.display());
    }
    if a.listen == "off" {
        anyhow::bail!("--listen off: serve needs an address");
    }
    let status = Arc::new(Status::new("serve", &a.out.display().to_string(), Arc::new(StageLoad::default())));
    let stop = Arc::new(AtomicBool::new(false));
    let (wake_tx, wake_rx) = crossbeam_channel::bounded::<()>(1);
    let site = Site {
        out: a.out.clone(),
        title: format!("rigsynth — {}", a.out.display()),
        show_queue: false,
    };
    let server = Server::start(&a.listen, status, stop, wake_tx, Some(site))?;
    // The address goes to stdout even under -q: a script needs it to use the page.
    match server.addr {
        Some(addr) => out!("serving {} on http://{addr}/", a.out.display()),
        None => anyhow::bail!("--listen {}: no address bound", a.listen),
    }
    // A signal (SIGINT, SIGTERM) wakes us; then stop.
    let _ = wake_rx.recv();
    server.shutdown();
    Ok(true)
}
