//! The review page: a read-only web page of an output folder, served by the daemon's status
//! endpoint (`rigsynth watch`, at `/`) and by `rigsynth serve OUT` for a batch output folder.
//!
//! * `GET /` — the index ([`page::index`]): the daemon's queue (each job's state and stage), the
//!   failures with their reasons, every cache with its preview, QC figures and files;
//! * `GET /cache/<name>` — the cache's 3D viewer ([`page::viewer`], `assets/viewer.js`);
//! * `GET /files/<name>/<path>` — a file of a cache, only one its manifest lists
//!   ([`catalog::known_file`]): nothing else of the disk is reachable;
//! * `GET /takes/<name>/<take>/<file>` — a file of a take of the cache (`rigsynth animate`'s
//!   `OUT/<name>-takes/<take>/`), only one its `take.json` lists ([`catalog::known_take_file`]);
//! * `GET /assets/<path>` — the viewer's JavaScript, embedded in the binary ([`assets`]):
//!   three.js 0.188.0 (MIT, vendored from npm with its licence) and `viewer.js`. Nothing is
//!   fetched from elsewhere at run time.

pub mod assets;
pub mod catalog;
pub mod page;

use std::path::PathBuf;

use crate::confine::percent_decode;

pub use page::QueuedJob;

/// An answer to a request.
#[derive(Debug)]
pub struct Reply {
    /// HTTP status.
    pub status: u16,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// The body.
    pub body: Vec<u8>,
}

impl Reply {
    fn ok(content_type: &'static str, body: Vec<u8>) -> Reply {
        Reply {
            status: 200,
            content_type,
            body,
        }
    }

    fn not_found(what: &str) -> Reply {
        Reply {
            status: 404,
            content_type: "text/plain; charset=utf-8",
            body: format!("not found: {what}\n").into_bytes(),
        }
    }
}

/// The folder a review page shows.
#[derive(Clone, Debug)]
pub struct Site {
    /// The output folder (caches in sub-folders, batch summaries in `.rigsynth-batch/`).
    pub out: PathBuf,
    /// The page title.
    pub title: String,
    /// Whether the page has a queue (the daemon's; `serve` has none).
    pub show_queue: bool,
}

impl Site {
    /// The answer to `GET path` (the URL path, still percent-encoded), or None for a path the
    /// page does not own (the caller answers it: the daemon's `/healthz`, …). `queue`: the
    /// daemon's jobs, shown when [`Site::show_queue`].
    pub fn respond(&self, path: &str, queue: &[QueuedJob]) -> Option<Reply> {
        let queue = self.show_queue.then_some(queue);
        const HTML: &str = "text/html; charset=utf-8";
        if path == "/" || path == "/index.html" {
            let caches = catalog::caches(&self.out);
            let failures = catalog::batch_failures(&self.out);
            return Some(Reply::ok(HTML, page::index(&self.title, queue, &failures, &caches).into_bytes()));
        }
        if let Some(rest) = path.strip_prefix("/assets/") {
            return Some(match assets::get(rest) {
                Some((body, kind)) => Reply::ok(kind, body.to_vec()),
                None => Reply::not_found(path),
            });
        }
        if let Some(name) = path.strip_prefix("/cache/") {
            let Some(name) = percent_decode(name) else {
                return Some(Reply::not_found(path));
            };
            return Some(match catalog::cache(&self.out, &name) {
                Some(c) => match c.file_of_kind("glb") {
                    Some(glb) => {
                        let takes = catalog::takes(&self.out, &name);
                        Reply::ok(HTML, page::viewer(&c, &glb, &takes).into_bytes())
                    }
                    None => Reply::not_found(&format!("{name} has no .glb to view (write it with --formats glb)")),
                },
                None => Reply::not_found(path),
            });
        }
        if let Some(rest) = path.strip_prefix("/takes/") {
            let found = percent_decode(rest).and_then(|rest| {
                let (name, rest) = rest.split_once('/')?;
                let (take, file) = rest.split_once('/')?;
                Some((file.to_string(), catalog::known_take_file(&self.out, name, take, file)?))
            });
            return Some(file_reply(path, found));
        }
        if let Some(rest) = path.strip_prefix("/files/") {
            let found = percent_decode(rest).and_then(|rest| {
                let (name, file) = rest.split_once('/')?;
                Some((file.to_string(), catalog::known_file(&self.out, name, file)?))
            });
            return Some(file_reply(path, found));
        }
        None
    }
}

/// The reply for a known file `(name, path on disk)` (read as a regular file of bounded size),
/// or 404 for `path` when there is none or it cannot be read.
fn file_reply(path: &str, found: Option<(String, PathBuf)>) -> Reply {
    let body = found.and_then(|(file, at)| {
        crate::confine::read_regular(&at, crate::confine::MAX_MESH_BYTES)
            .ok()
            .map(|b| (file, b))
    });
    match body {
        Some((file, body)) => Reply::ok(content_type(&file), body),
        None => Reply::not_found(path),
    }
}

/// The content type of a cache file, by its extension.
fn content_type(file: &str) -> &'static str {
    match file.rsplit('.').next().unwrap_or("") {
        "glb" => "model/gltf-binary",
        "gltf" => "model/gltf+json",
        "bin" => "application/octet-stream",
        "png" => "image/png",
        "json" => "application/json",
        "usda" | "obj" => "text/plain; charset=utf-8",
        "exr" => "image/x-exr",
        _ => "application/octet-stream",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_known_files_are_served() {
        let d = tempfile::tempdir().unwrap();
        let cache = d.path().join("anna");
        std::fs::create_dir_all(&cache).unwrap();
        std::fs::write(cache.join("anna.glb"), b"glb").unwrap();
        std::fs::write(cache.join("secret.txt"), b"no").unwrap();
        std::fs::write(d.path().join("model.rsm"), b"no").unwrap();
        std::fs::write(
            cache.join("manifest.json"),
            r#"{"name":"anna","method":"global-local","expressions":[{"name":"jawOpen"}],"outputs":[{"path":"anna.glb","kind":"glb"}],"diagnostics":{}}"#,
        )
        .unwrap();
        let site = Site {
            out: d.path().to_path_buf(),
            title: "t".into(),
            show_queue: false,
        };
        let get = |p: &str| site.respond(p, &[]).map(|r| r.status);
        assert_eq!(get("/files/anna/anna.glb"), Some(200));
        assert_eq!(get("/files/anna/manifest.json"), Some(200));
        for bad in [
            "/files/anna/secret.txt",
            "/files/anna/../model.rsm",
            "/files/anna/%2e%2e/model.rsm",
            "/files/../model.rsm",
            "/files/%2e%2e/model.rsm",
            "/files/anna//etc/passwd",
            "/files/nobody/anna.glb",
            "/cache/nobody",
            "/assets/../Cargo.toml",
        ] {
            assert_eq!(get(bad), Some(404), "{bad}");
        }
        assert_eq!(get("/cache/anna"), Some(200));
        assert_eq!(get("/healthz"), None);
        let index = String::from_utf8(site.respond("/", &[]).unwrap().body).unwrap();
        assert!(index.contains("anna") && index.contains("global-local"), "{index}");
    }
}
