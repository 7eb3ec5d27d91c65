//! The tokio side of the daemon, on its own thread: SIGINT/SIGTERM handling and the status
//! endpoint (HTTP/1.1 on 127.0.0.1 by default):
//!
//! * `GET /healthz` — `ok` (200) while the daemon runs;
//! * `GET /metrics` — Prometheus text ([`Status::metrics_text`]);
//! * `GET /jobs` — JSON: the jobs in flight and the last finished ones;
//! * `GET /`, `/cache/<name>`, `/files/…`, `/assets/…` — the review page of the output folder
//!   ([`crate::review`]) when one is given: the queue, the failures, every cache and its viewer.
//!
//! A signal sets the stop flag and wakes the daemon's loop; the loop then stops claiming, lets
//! the in-flight scans finish and puts claimed, unstarted ones back.
//!
//! The endpoint is a side channel and never starves the pipeline: at most
//! [`MAX_CONNECTIONS`] connections at once (more are closed as soon as they are accepted),
//! request headers within [`HEADER_TIMEOUT`] (also the idle time allowed between keep-alive
//! requests), a connection closed after [`CONNECTION_LIFETIME`] whatever it does, requests of
//! at most [`MAX_REQUEST_BYTES`] (header buffer; bodies are never read), and an accept error
//! (out of file descriptors) only pauses accepting for a moment. [`raise_open_file_limit`]
//! lifts the soft open-file limit to the hard one at start.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::Sender;
use http_body_util::Full;
use hyper::body::{Bytes, Incoming};
use hyper::{Request, Response};
use hyper_util::rt::{TokioIo, TokioTimer};

use super::status::Status;
use crate::review::{QueuedJob, Site};

/// Most connections served at once; more are closed at once.
pub const MAX_CONNECTIONS: usize = 64;
/// Time a client has to send a request's headers (and the idle time between keep-alive requests).
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest life of one connection.
pub const CONNECTION_LIFETIME: Duration = Duration::from_secs(30);
/// Largest request head (request line and headers), bytes.
pub const MAX_REQUEST_BYTES: usize = 16 * 1024;
/// Pause after a failed accept (e.g. out of file descriptors) before accepting again.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(200);

/// Raises this process's soft limit of open files to its hard limit; returns (before, after).
/// A failure is returned, never fatal to the caller.
#[allow(clippy::unnecessary_cast)] // `rlim_t` is not `u64` on every target
pub fn raise_open_file_limit() -> std::io::Result<(u64, u64)> {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit only read and write the struct passed.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let before = lim.rlim_cur as u64;
    if lim.rlim_cur < lim.rlim_max {
        lim.rlim_cur = lim.rlim_max;
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &lim) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok((before, lim.rlim_cur as u64))
}

/// Errors starting the tokio side.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The status endpoint's address could not be bound (in use, no permission) or set
    /// non-blocking.
    #[error("cannot listen on {addr}: {source} (another daemon on this port? pick another with --listen, or --listen off)")]
    Bind {
        /// The `--listen` address, as given.
        addr: String,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The `--listen` value is neither `off` nor a `host:port` socket address; the value is it.
    #[error("invalid --listen address {0:?} (expected host:port, e.g. 127.0.0.1:9478, or off)")]
    Address(String),
    /// The tokio runtime, its signal handlers (SIGTERM, SIGINT) or the status thread could not be
    /// started.
    #[error("cannot start the async runtime: {0}")]
    Runtime(#[source] std::io::Error),
}

/// The running tokio thread; dropping it (or [`Server::shutdown`]) stops the endpoint.
pub struct Server {
    /// The bound address (when listening).
    pub addr: Option<SocketAddr>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Binds `listen` ("off": no endpoint) and starts the thread: signals set `stop` and send
    /// on `wake`. With `site`, the review page of its folder is served too.
    pub fn start(
        listen: &str,
        status: Arc<Status>,
        stop: Arc<AtomicBool>,
        wake: Sender<()>,
        site: Option<Site>,
    ) -> Result<Server, ServerError> {
        let site = site.map(Arc::new);
        let listener = if listen == "off" {
            None
        } else {
            let addr: SocketAddr = listen.parse().map_err(|_| ServerError::Address(listen.to_string()))?;
            let l = std::net::TcpListener::bind(addr).map_err(|source| ServerError::Bind {
                addr: listen.to_string(),
                source,
            })?;
            l.set_nonblocking(true).map_err(|source| ServerError::Bind {
                addr: listen.to_string(),
                source,
            })?;
            Some(l)
        };
        let addr = listener.as_ref().and_then(|l| l.local_addr().ok());
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(ServerError::Runtime)?;
        // Install the signal handlers before returning, so no early signal kills the process.
        let signals = rt.block_on(async {
            use tokio::signal::unix::{signal, SignalKind};
            Ok::<_, std::io::Error>((signal(SignalKind::terminate())?, signal(SignalKind::interrupt())?))
        });
        let (mut term, mut int) = signals.map_err(ServerError::Runtime)?;
        let (tx, mut rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("rigsynth-status".into())
            .spawn(move || {
                rt.block_on(async move {
                    let listener = listener.and_then(|l| tokio::net::TcpListener::from_std(l).ok());
                    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
                    let mut accept_warned = false;
                    loop {
                        tokio::select! {
                            _ = term.recv() => { stop.store(true, Ordering::SeqCst); let _ = wake.try_send(()); }
                            _ = int.recv() => { stop.store(true, Ordering::SeqCst); let _ = wake.try_send(()); }
                            _ = &mut rx => break,
                            conn = accept(listener.as_ref()) => match conn {
                                Ok(stream) => {
                                    accept_warned = false;
                                    // Over the limit: closed at once (dropping it), so idle
                                    // clients never hold more than MAX_CONNECTIONS descriptors.
                                    let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else { continue };
                                    let status = Arc::clone(&status);
                                    let site = site.clone();
                                    tokio::spawn(async move {
                                        let service = hyper::service::service_fn(move |req| respond(req, Arc::clone(&status), site.clone()));
                                        let conn = hyper::server::conn::http1::Builder::new()
                                            .timer(TokioTimer::new())
                                            .header_read_timeout(HEADER_TIMEOUT)
                                            .max_buf_size(MAX_REQUEST_BYTES)
                                            .max_headers(64)
                                            .serve_connection(TokioIo::new(stream), service);
                                        let _ = tokio::time::timeout(CONNECTION_LIFETIME, conn).await;
                                        drop(slot);
                                    });
                                }
                                Err(e) => {
                                    // Out of descriptors or a passing network error: the status
                                    // endpoint pauses, the daemon goes on.
                                    if !accept_warned {
                                        tracing::warn!("status endpoint: cannot accept a connection: {e} (pausing {} ms)", ACCEPT_BACKOFF.as_millis());
                                        accept_warned = true;
                                    }
                                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                                }
                            },
                        }
                    }
                });
            })
            .map_err(ServerError::Runtime)?;
        Ok(Server {
            addr,
            shutdown: Some(tx),
            thread: Some(thread),
        })
    }

    /// Stops the endpoint and joins the thread.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The next connection (or the accept error), or never when not listening.
async fn accept(listener: Option<&tokio::net::TcpListener>) -> std::io::Result<tokio::net::TcpStream> {
    match listener {
        Some(l) => l.accept().await.map(|(s, _)| s),
        None => std::future::pending().await,
    }
}

async fn respond(req: Request<Incoming>, status: Arc<Status>, site: Option<Arc<Site>>) -> Result<Response<Full<Bytes>>, Infallible> {
    let reply = |code: u16, kind: &str, body: Vec<u8>| {
        let mut r = Response::new(Full::new(Bytes::from(body)));
        *r.status_mut() = hyper::StatusCode::from_u16(code).unwrap_or(hyper::StatusCode::OK);
        if let Ok(v) = hyper::header::HeaderValue::from_str(kind) {
            r.headers_mut().insert(hyper::header::CONTENT_TYPE, v);
        }
        r
    };
    if req.method() != hyper::Method::GET && req.method() != hyper::Method::HEAD {
        return Ok(reply(405, "text/plain", b"only GET\n".to_vec()));
    }
    Ok(match req.uri().path() {
        "/healthz" => reply(200, "text/plain", b"ok\n".to_vec()),
        "/metrics" => reply(
            200,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
            status.metrics_text().into_bytes(),
        ),
        "/jobs" => reply(200, "application/json", format!("{:#}\n", status.jobs_json()).into_bytes()),
        path => {
            let page = site.as_deref().and_then(|site| {
                let queue = if site.show_queue { queued_jobs(&status) } else { Vec::new() };
                site.respond(path, &queue)
            });
            match page {
                Some(p) => reply(p.status, p.content_type, p.body),
                None => reply(404, "text/plain", b"not found: try /, /healthz, /metrics or /jobs\n".to_vec()),
            }
        }
    })
}

/// The daemon's jobs as the review page's queue shows them, newest change first.
fn queued_jobs(status: &Status) -> Vec<QueuedJob> {
    let jobs = status.jobs_json();
    let mut out: Vec<QueuedJob> = jobs["jobs"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|j| {
                    let text = |k: &str| j[k].as_str().unwrap_or("").to_string();
                    QueuedJob {
                        scan: text("scan"),
                        state: text("state"),
                        stage: text("stage"),
                        updated: text("updated"),
                        error: text("error"),
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    out.sort_by(|a, b| b.updated.cmp(&a.updated));
    out
}
