//! What the status endpoint shows: the jobs (`/jobs`, JSON) and the metrics (`/metrics`,
//! Prometheus/OpenMetrics text): jobs by state, finished jobs by outcome, per-stage latency
//! histograms, per-stage queue depths and busy workers, scans waiting in the ingest folders.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicI64, AtomicU64};
use std::sync::{Arc, Mutex, PoisonError};

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;

use crate::pipeline::job::Stage;
use crate::pipeline::stages::StageLoad;

/// Finished jobs kept for `/jobs`.
const KEEP_FINISHED: usize = 500;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StateLabel {
    state: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StageLabel {
    stage: String,
}

/// One job as `/jobs` shows it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct JobView {
    /// This daemon's number for the job, counting from its start (not kept across restarts).
    pub id: u64,
    /// File name of the scan (in its current folder).
    pub scan: String,
    /// Ingest folder it came from, relative to the root.
    pub origin: String,
    /// `claimed`, `running`, `done`, `skipped`, `failed` or `returned`.
    pub state: String,
    /// Stage it is in (running) or failed in.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage: Option<Stage>,
    /// When it was claimed, RFC 3339 UTC.
    pub claimed: String,
    /// Last change, RFC 3339 UTC.
    pub updated: String,
    /// Done or skipped: the cache folder (`out/<file stem>`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cache: Option<String>,
    /// Failed: what went wrong, human-readable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Seconds per stage, once finished.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub seconds: BTreeMap<String, f64>,
}

/// The daemon's live status, shared with the endpoint.
pub struct Status {
    registry: Registry,
    finished: Family<StateLabel, Counter>,
    current: Family<StateLabel, Gauge>,
    stage_seconds: Family<StageLabel, Histogram, fn() -> Histogram>,
    queued: Family<StageLabel, Gauge>,
    busy: Family<StageLabel, Gauge>,
    waiting: Gauge<i64, AtomicI64>,
    heartbeat: Gauge<i64, AtomicI64>,
    retries: Counter<u64, AtomicU64>,
    load: Arc<StageLoad>,
    jobs: Mutex<BTreeMap<u64, JobView>>,
    /// Per stage: total seconds and jobs, over every finished job.
    stage_totals: Mutex<BTreeMap<String, (f64, u64)>>,
    /// The model in use: (path, content hash), for `/jobs`.
    model: Mutex<(String, String)>,
    /// Node name and root, for `/healthz` and `/jobs`.
    pub node: String,
    /// The watched root folder, as configured.
    pub root: String,
}

fn stage_histogram() -> Histogram {
    // 10 ms … ~5.5 min.
    Histogram::new(exponential_buckets(0.01, 2.0, 16))
}

impl Status {
    /// An empty status of daemon `node` on `root`, its Prometheus metrics (prefix `rigsynth`)
    /// registered; `load` is the pipeline's per-stage queue and worker counts.
    pub fn new(node: &str, root: &str, load: Arc<StageLoad>) -> Status {
        let mut registry = Registry::with_prefix("rigsynth");
        let finished = Family::<StateLabel, Counter>::default();
        let current = Family::<StateLabel, Gauge>::default();
        let stage_seconds = Family::<StageLabel, Histogram, fn() -> Histogram>::new_with_constructor(stage_histogram as fn() -> Histogram);
        let queued = Family::<StageLabel, Gauge>::default();
        let busy = Family::<StageLabel, Gauge>::default();
        let waiting = Gauge::<i64, AtomicI64>::default();
        let heartbeat = Gauge::<i64, AtomicI64>::default();
        let retries = Counter::<u64, AtomicU64>::default();
        registry.register(
            "jobs_finished",
            "Jobs finished since start, by outcome (done, skipped, failed, returned)",
            finished.clone(),
        );
        registry.register(
            "jobs",
            "Jobs claimed by this daemon now, by state (claimed = waiting for the pipeline; else the stage)",
            current.clone(),
        );
        registry.register("stage_seconds", "Time a job spends in each pipeline stage", stage_seconds.clone());
        registry.register("stage_queue_depth", "Jobs waiting for a worker of each stage", queued.clone());
        registry.register("stage_busy_workers", "Workers of each stage working on a job", busy.clone());
        registry.register(
            "ingest_waiting_scans",
            "Scans in the ingest folders not claimed yet",
            waiting.clone(),
        );
        registry.register(
            "heartbeat_unixtime",
            "When the daemon last wrote its journal (seconds since 1970)",
            heartbeat.clone(),
        );
        registry.register("retries", "Transient failures retried", retries.clone());
        for state in ["done", "skipped", "failed", "returned"] {
            let _ = finished.get_or_create(&StateLabel { state: state.into() });
        }
        for stage in Stage::PIPELINE {
            let _ = stage_seconds.get_or_create(&StageLabel {
                stage: stage.name().into(),
            });
        }
        Status {
            registry,
            finished,
            current,
            stage_seconds,
            queued,
            busy,
            waiting,
            heartbeat,
            retries,
            load,
            jobs: Mutex::new(BTreeMap::new()),
            stage_totals: Mutex::new(BTreeMap::new()),
            model: Mutex::new((String::new(), String::new())),
            node: node.into(),
            root: root.into(),
        }
    }

    fn jobs(&self) -> std::sync::MutexGuard<'_, BTreeMap<u64, JobView>> {
        self.jobs.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Records or updates a job.
    pub fn upsert(&self, view: JobView) {
        let mut jobs = self.jobs();
        let finished = matches!(view.state.as_str(), "done" | "skipped" | "failed" | "returned");
        if finished {
            self.finished.get_or_create(&StateLabel { state: view.state.clone() }).inc();
            let mut totals = self.stage_totals.lock().unwrap_or_else(PoisonError::into_inner);
            for (stage, s) in &view.seconds {
                self.stage_seconds.get_or_create(&StageLabel { stage: stage.clone() }).observe(*s);
                let t = totals.entry(stage.clone()).or_default();
                t.0 += s;
                t.1 += 1;
            }
        }
        jobs.insert(view.id, view);
        if finished {
            let done: Vec<u64> = jobs
                .iter()
                .filter(|(_, v)| matches!(v.state.as_str(), "done" | "skipped" | "failed" | "returned"))
                .map(|(&id, _)| id)
                .collect();
            for id in done.iter().take(done.len().saturating_sub(KEEP_FINISHED)) {
                jobs.remove(id);
            }
        }
    }

    /// Changes a job's state (and stage).
    pub fn set_state(&self, id: u64, state: &str, stage: Option<Stage>) {
        if let Some(v) = self.jobs().get_mut(&id) {
            v.state = state.into();
            v.stage = stage.or(v.stage);
            v.updated = super::failure::rfc3339(std::time::SystemTime::now());
        }
    }

    /// Counts one transient failure retried (`rigsynth_retries`).
    pub fn retried(&self) {
        self.retries.inc();
    }

    /// Sets the number of scans in the ingest folders not claimed yet
    /// (`rigsynth_ingest_waiting_scans`).
    pub fn set_waiting(&self, n: usize) {
        self.waiting.set(n as i64);
    }

    /// The model now in use.
    pub fn set_model(&self, path: &str, hash: &str) {
        *self.model.lock().unwrap_or_else(PoisonError::into_inner) = (path.to_string(), hash.to_string());
    }

    /// Sets when the journal was last written, seconds since 1970
    /// (`rigsynth_heartbeat_unixtime`).
    pub fn set_heartbeat(&self, unix: u64) {
        self.heartbeat.set(unix as i64);
    }

    /// `/jobs`: every job in flight and the last finished ones.
    pub fn jobs_json(&self) -> serde_json::Value {
        let jobs: Vec<JobView> = self.jobs().values().cloned().collect();
        let (path, hash) = self.model.lock().unwrap_or_else(PoisonError::into_inner).clone();
        serde_json::json!({"node": self.node, "root": self.root, "model": {"path": path, "hash": hash}, "jobs": jobs})
    }

    /// `/metrics`: the text exposition.
    pub fn metrics_text(&self) -> String {
        let mut by_state: BTreeMap<String, i64> = std::iter::once("claimed")
            .chain(Stage::PIPELINE.iter().map(|s| s.name()))
            .map(|s| (s.to_string(), 0))
            .collect();
        for v in self.jobs().values() {
            match v.state.as_str() {
                "claimed" => *by_state.entry("claimed".into()).or_default() += 1,
                "running" => *by_state.entry(v.stage.map_or("ingest", |s| s.name()).into()).or_default() += 1,
                _ => {}
            }
        }
        for (state, n) in by_state {
            self.current.get_or_create(&StateLabel { state }).set(n);
        }
        for stage in Stage::PIPELINE {
            let l = StageLabel {
                stage: stage.name().into(),
            };
            self.queued.get_or_create(&l).set(self.load.queued(stage) as i64);
            self.busy.get_or_create(&l).set(self.load.busy(stage) as i64);
        }
        let mut out = String::new();
        if prometheus_client::encoding::text::encode(&mut out, &self.registry).is_err() {
            out.clear();
        }
        out
    }

    /// Mean seconds per stage over the finished jobs that went through it.
    pub fn stage_means(&self) -> BTreeMap<String, f64> {
        self.stage_totals
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .map(|(k, &(s, n))| (k.clone(), s / n.max(1) as f64))
            .collect()
    }
}
