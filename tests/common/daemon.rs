//! A running `rigsynth watch` for tests: its JSON log lines as they come, waiting for states,
//! stopping it by pid.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

/// A daemon started with `--log-format json`.
pub struct Daemon {
    pub child: Child,
    lines: Receiver<serde_json::Value>,
    /// Every line received so far.
    pub log: Vec<serde_json::Value>,
    /// The status address (host:port), when listening.
    pub addr: Option<String>,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Daemon {
    /// Starts `rigsynth --log-format json watch ARGS` and waits for its `watching` line.
    pub fn start(args: &[&str]) -> Daemon {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
            .arg("--log-format")
            .arg("json")
            .arg("watch")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start rigsynth watch");
        let stdout = child.stdout.take().unwrap();
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let v = serde_json::from_str(&line).unwrap_or_else(|_| serde_json::json!({"state": "text", "text": line}));
                if tx.send(v).is_err() {
                    break;
                }
            }
        });
        let stderr = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
        let mut d = Daemon {
            child,
            lines: rx,
            log: Vec::new(),
            addr: None,
            stderr: Some(stderr),
        };
        let first = d
            .wait_for(Duration::from_secs(60), |l| l["state"] == "watching")
            .unwrap_or_else(|| panic!("the daemon did not start: {:?}", d.log));
        d.addr = first["status"].as_str().map(|a| a.trim_start_matches("http://").to_string());
        d
    }

    /// Waits up to `limit` for a log line matching `pred` (received after the previous wait's
    /// match or earlier but not yet matched); returns it.
    pub fn wait_for(&mut self, limit: Duration, pred: impl Fn(&serde_json::Value) -> bool) -> Option<serde_json::Value> {
        let t0 = Instant::now();
        loop {
            if let Some(l) = self.log.iter().find(|l| pred(l) && l.get("_seen").is_none()) {
                let l = l.clone();
                if let Some(x) = self.log.iter_mut().find(|x| **x == l) {
                    x["_seen"] = true.into();
                }
                return Some(l);
            }
            let left = limit.checked_sub(t0.elapsed())?;
            match self.lines.recv_timeout(left.min(Duration::from_millis(200))) {
                Ok(v) => self.log.push(v),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    if self.log.iter().any(|l| pred(l) && l.get("_seen").is_none()) {
                        continue;
                    }
                    return None;
                }
            }
        }
    }

    /// Waits for the line of state `state` about a file named `name` (its last path component).
    pub fn wait_state(&mut self, state: &str, name: &str, limit: Duration) -> serde_json::Value {
        let found = self.wait_for(limit, |l| {
            l["state"] == state
                && l["scan"]
                    .as_str()
                    .is_some_and(|s| Path::new(s).file_name().is_some_and(|n| n.to_string_lossy() == name))
        });
        found.unwrap_or_else(|| {
            panic!(
                "no {state:?} line for {name:?} within {limit:?}; alive: {}; log:\n{}",
                self.alive(),
                self.log.iter().map(|l| l.to_string()).collect::<Vec<_>>().join("\n")
            )
        })
    }

    /// Whether the process still runs.
    pub fn alive(&mut self) -> bool {
        self.child.try_wait().ok().flatten().is_none()
    }

    /// SIGTERM, then waits for the exit; returns the exit code and stderr.
    pub fn stop(mut self) -> (Option<i32>, String, Vec<serde_json::Value>) {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let t0 = Instant::now();
        let code = loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                break st.code();
            }
            if t0.elapsed() > Duration::from_secs(120) {
                let _ = self.child.kill();
                panic!("no exit after SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        self.log.extend(self.lines.try_iter());
        let stderr = self.stderr.take().and_then(|h| h.join().ok()).unwrap_or_default();
        (code, stderr, std::mem::take(&mut self.log))
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.alive() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The file names in `dir`, sorted (empty when it does not exist).
pub fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// Drops `from` into `dir` as `name` the way a careful client does: a `.part` copy renamed.
pub fn drop_scan(from: &Path, dir: &Path, name: &str) -> PathBuf {
    let tmp = dir.join(format!("{name}.part"));
    std::fs::copy(from, &tmp).unwrap();
    let to = dir.join(name);
    std::fs::rename(&tmp, &to).unwrap();
    to
}

/// The error report beside a failed scan.
pub fn report(failed: &Path, name: &str) -> serde_json::Value {
    let p = failed.join(format!("{name}.error.json"));
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}; failed/ holds {:?}", p.display(), names(failed))))
        .unwrap()
}

/// Whether this process runs as root (mounts, chattr).
pub fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .map(|s| s.lines().any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0")))
        .unwrap_or(false)
}

/// Runs a command quietly; whether it succeeded.
pub fn run_ok(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}
