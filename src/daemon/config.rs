//! The daemon's configuration file (TOML, `schemas/watch-config.schema.json`). Every setting
//! has a default, so an empty file (or none) is a valid configuration; command-line flags of
//! `rigsynth watch` override the file's top-level settings. Documented in
//! `docs/operations.md`.
//!
//! ```toml
//! root = "/mnt/scans/rigsynth"       # holds ingest/ processing/ done/ failed/ out/ journal/
//! model = "/mnt/models/studio.rsm"
//! listen = "127.0.0.1:9478"          # status endpoint; "off" disables it
//! node = "render-07"                 # default: the host name
//! poll_ms = 1000
//! stable_ms = 2000
//! notify = true                      # false: polling only (network shares)
//! retries = 2
//! retry_delay_ms = 500
//! lease_s = 30
//!
//! [workers]
//! local_expression = 2
//!
//! [job]
//! formats = ["glb", "usda"]
//!
//! [[ingest]]
//! path = "ingest"
//!
//! [[ingest]]
//! path = "ingest-preview"
//! method = "transfer"
//! formats = ["glb", "preview"]
//! ```

use std::path::{Component, Path, PathBuf};

use crate::pipeline::options::JobOptions;
use crate::pipeline::stages::StageCounts;

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct WatchConfig {
    /// The root folder (relative paths: to the config file's folder).
    pub root: PathBuf,
    /// The trained model file (relative paths: to the config file's folder).
    pub model: Option<PathBuf>,
    /// Address of the status endpoint (`/healthz`, `/metrics`, `/jobs`), or "off".
    pub listen: String,
    /// This daemon's name in the journal; one daemon per name. Default: the host name.
    pub node: Option<String>,
    /// Milliseconds between listings of the ingest folders (also the fallback when file
    /// system events are not delivered, e.g. on network shares).
    pub poll_ms: u64,
    /// Milliseconds a scan's size and mtime must stay unchanged before it is claimed.
    pub stable_ms: u64,
    /// Use file system events (inotify) to notice scans at once; polling runs anyway.
    pub notify: bool,
    /// Extra attempts after a transient failure (a file vanished or unreadable mid-read).
    pub retries: u32,
    /// Milliseconds before the first retry (doubled for each further one).
    pub retry_delay_ms: u64,
    /// Seconds without a heartbeat after which another daemon's claimed scans are taken over.
    pub lease_s: u64,
    /// Workers per pipeline stage.
    pub workers: StageCounts,
    /// Job options for every scan (an ingest folder's and a scan's sidecar override them).
    pub job: JobOptions,
    /// The ingest folders (inside the root). Default: one, `ingest`.
    pub ingest: Vec<IngestFolder>,
}

/// One watched folder and the job options of its scans.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IngestFolder {
    /// Relative to the root, inside it (e.g. `ingest`, `ingest/preview`).
    pub path: PathBuf,
    /// Options for this folder's scans.
    #[serde(flatten)]
    pub job: JobOptions,
}

/// Default address of the status endpoint.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:9478";

impl Default for WatchConfig {
    fn default() -> Self {
        WatchConfig {
            root: PathBuf::from("watch_dirs"),
            model: None,
            listen: DEFAULT_LISTEN.to_string(),
            node: None,
            poll_ms: 1000,
            stable_ms: 2000,
            notify: true,
            retries: 2,
            retry_delay_ms: 500,
            lease_s: 30,
            workers: StageCounts::default(),
            job: JobOptions::default(),
            ingest: vec![IngestFolder {
                path: PathBuf::from("ingest"),
                job: JobOptions::default(),
            }],
        }
    }
}

/// Why the configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read (missing, not a regular file, too large, not UTF-8).
    #[error("{file}: cannot read the config file: {source}")]
    Read {
        /// Path of the config file, as given.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML of this configuration (syntax, an unknown key, a wrongly typed value).
    #[error("{file}: not a valid rigsynth watch config: {message}")]
    Parse {
        /// Path of the config file, as given.
        file: PathBuf,
        /// The TOML parser's message, with the position.
        message: String,
    },
    /// The configuration parses but a value is unusable (zero `poll_ms` or `lease_s`, a bad node
    /// name, an ingest folder outside the root or listed twice, invalid job options, …).
    #[error("{file}: {what}")]
    Invalid {
        /// Path of the config file, as given.
        file: PathBuf,
        /// Which setting is wrong and why, human-readable.
        what: String,
    },
}

impl WatchConfig {
    /// Reads `file`; relative `root` and `model` paths are taken relative to its folder.
    pub fn load(file: &Path) -> Result<WatchConfig, ConfigError> {
        let text = crate::confine::read_text(file, crate::confine::MAX_SMALL_BYTES).map_err(|source| ConfigError::Read {
            file: file.to_path_buf(),
            source,
        })?;
        let mut c = WatchConfig::parse(&text, file)?;
        let base = file.parent().unwrap_or(Path::new(""));
        if c.root.is_relative() {
            c.root = base.join(&c.root);
        }
        if let Some(m) = &c.model {
            if m.is_relative() {
                c.model = Some(base.join(m));
            }
        }
        c.validate(file)?;
        Ok(c)
    }

    /// Parses config text (not yet validated, paths as written); `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<WatchConfig, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Checks the values (`file` names the source in errors).
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let invalid = |what: String| ConfigError::Invalid {
            file: file.to_path_buf(),
            what,
        };
        self.workers.validate().map_err(|w| invalid(format!("[workers]: {w}")))?;
        if self.poll_ms == 0 {
            return Err(invalid("poll_ms must be at least 1".into()));
        }
        if self.lease_s == 0 {
            return Err(invalid("lease_s must be at least 1".into()));
        }
        if let Some(n) = &self.node {
            if n.is_empty() || !n.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) || n.starts_with('.') {
                return Err(invalid(format!("node {n:?}: use letters, digits, '-', '_' and '.'")));
            }
        }
        if self.ingest.is_empty() {
            return Err(invalid("at least one [[ingest]] folder is needed".into()));
        }
        self.job.validate(file).map_err(|e| invalid(format!("[job]: {e}")))?;
        let mut seen = std::collections::BTreeSet::new();
        for f in &self.ingest {
            let rel = inside_root(&f.path).ok_or_else(|| {
                invalid(format!(
                    "ingest folder {}: must be a relative path inside the root (no '..')",
                    f.path.display()
                ))
            })?;
            let first = rel
                .components()
                .next()
                .and_then(|c| c.as_os_str().to_str())
                .unwrap_or_default()
                .to_string();
            if ["processing", "done", "failed", "out", "journal"].contains(&first.as_str()) {
                return Err(invalid(format!(
                    "ingest folder {}: {first}/ is the daemon's own folder",
                    f.path.display()
                )));
            }
            if !seen.insert(rel.clone()) {
                return Err(invalid(format!("ingest folder {} is listed twice", f.path.display())));
            }
            f.job
                .validate(file)
                .map_err(|e| invalid(format!("ingest folder {}: {e}", f.path.display())))?;
        }
        Ok(())
    }
}

/// `path` normalised when it is relative and stays inside the folder it is relative to.
pub fn inside_root(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::Normal(x) => out.push(x),
            Component::CurDir => {}
            _ => return None,
        }
    }
    (!out.as_os_str().is_empty()).then_some(out)
}

/// This machine's host name (for the default node name), or "node".
pub fn host_name() -> String {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let clean: String = raw
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || "-_.".contains(*c))
        .collect();
    if clean.is_empty() || clean.starts_with('.') {
        "node".to_string()
    } else {
        clean
    }
}

/// A generated JSON Schema with its `$id` and description.
fn schema_of(schema: schemars::Schema, file: &str, description: &str) -> serde_json::Value {
    let mut v = serde_json::to_value(schema).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("$id".into(), format!("https://rigsynth.dev/schemas/{file}").into());
        o.insert("description".into(), description.into());
    }
    v
}

/// The JSON Schema of the config file, as committed in `schemas/watch-config.schema.json`.
pub fn schema() -> serde_json::Value {
    schema_of(
        schemars::schema_for!(WatchConfig),
        "watch-config.schema.json",
        "The `rigsynth watch --config FILE` configuration (TOML; this schema describes its data model). Every setting is optional.",
    )
}

/// The generated schemas of the daemon's and `batch`'s files: (file name in `schemas/`, schema).
pub fn schemas() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        ("watch-config.schema.json", schema()),
        ("job.schema.json", schema_of(schemars::schema_for!(super::sidecar::JobSidecar), "job.schema.json", "A scan's job sidecar `<scan>.job.json` (format rigsynth.job/1): per-job options for the daemon.")),
        ("journal.schema.json", schema_of(schemars::schema_for!(super::journal::JournalFile), "journal.schema.json", "A daemon's journal `ROOT/journal/<node>.json` (format rigsynth.journal/1): the scans it owns in processing/ and their states.")),
        ("batch-summary.schema.json", schema_of(schemars::schema_for!(crate::pipeline::shard_summary::ShardSummary), "batch-summary.schema.json", "A `batch` shard's summary `OUT/.rigsynth-batch/shard-<I>-of-<N>.json` (format rigsynth.batch-summary/1): what became of each of its scans.")),
        ("take.schema.json", schema_of(schemars::schema_for!(crate::take::json::TakeFile), "take.schema.json", "A take `<take>.json` (format rigsynth.take/1): blend shape weights over time, for `rigsynth animate`.")),
        ("take-report.schema.json", schema_of(schemars::schema_for!(crate::take::output::TakeReport), "take-report.schema.json", "`rigsynth animate`'s report `TAKES/<take>/take.json` (format rigsynth.take-report/1): how a take's columns drove a cache, and the files written.")),
        ("batch-report.schema.json", schema_of(schemars::schema_for!(crate::pipeline::batch_report::BatchReport), "batch-report.schema.json", "`batch --collect`'s report `OUT/.rigsynth-batch/report.json` (format rigsynth.batch-report/1): the shard summaries merged.")),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses_and_bad_values_are_named() {
        let doc = include_str!("config.rs");
        let example: String = doc
            .lines()
            .skip_while(|l| !l.starts_with("//! ```toml"))
            .skip(1)
            .take_while(|l| !l.starts_with("//! ```"))
            .map(|l| format!("{}\n", l.trim_start_matches("//!").trim_start()))
            .collect();
        let c: WatchConfig = toml::from_str(&example).unwrap();
        c.validate(Path::new("x.toml")).unwrap();
        assert_eq!(c.ingest.len(), 2);
        assert_eq!(c.ingest[1].job.method, Some(crate::synth::Method::TRANSFER));
        assert_eq!(c.workers.local_expression, 2);
        assert_eq!(c.workers.export, 1, "unset stages keep their default");
        let bad = |t: &str| {
            let c: Result<WatchConfig, _> = toml::from_str(t);
            match c {
                Err(e) => e.to_string(),
                Ok(c) => c.validate(Path::new("x.toml")).unwrap_err().to_string(),
            }
        };
        assert!(bad("pol_ms = 3").contains("pol_ms"));
        assert!(bad("[[ingest]]\npath = \"../elsewhere\"").contains("inside the root"));
        assert!(bad("[[ingest]]\npath = \"out\"").contains("own folder"));
        assert!(bad("[workers]\nexport = 0").contains("export"));
        assert!(bad("[job]\nformats = [\"fbx\"]").contains("fbx"));
        assert!(bad("[job]\nmethod = \"magic\"").contains("magic"));
    }

    /// `RIGSYNTH_WRITE_SCHEMAS=1 cargo test --release --lib committed_schemas` rewrites them.
    #[test]
    fn committed_schemas_are_current() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
        for (file, generated) in schemas() {
            let path = dir.join(file);
            if std::env::var_os("RIGSYNTH_WRITE_SCHEMAS").is_some() {
                std::fs::write(&path, format!("{generated:#}\n")).unwrap();
            }
            let committed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert_eq!(
                committed, generated,
                "{file} is stale: RIGSYNTH_WRITE_SCHEMAS=1 cargo test --release --lib committed_schemas"
            );
        }
    }
}
