//! The review page's HTML, written on the server: the index (the queue when a daemon serves it,
//! the failures with their reasons, every cache with its preview and QC figures) and one viewer
//! page per cache (the 3D viewer of `assets/viewer.js` on the cache's glb). No template engine:
//! a handful of tables, every user-controlled text escaped by [`esc`].

use std::fmt::Write as _;

use super::catalog::{CacheEntry, FailedScan, TakeEntry};

/// A job of the daemon's queue, as the index shows it.
#[derive(Clone, Debug)]
pub struct QueuedJob {
    /// The scan's file name.
    pub scan: String,
    /// `claimed`, `running`, `done`, `skipped`, `failed` or `returned`.
    pub state: String,
    /// The stage it is in or failed in.
    pub stage: String,
    /// Last change (RFC 3339).
    pub updated: String,
    /// Failed: why.
    pub error: String,
}

/// `s` with `& < > " '` escaped for HTML text and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `s` percent-encoded for a URL path segment (cache names and file paths in links).
pub fn url_segment(s: &str) -> String {
    let mut out = String::new();
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) {
            out.push(b as char);
        } else {
            let _ = write!(out, "%{b:02X}");
        }
    }
    out
}

const STYLE: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:0;background:#f4f5f7;color:#1d2026}\
header{background:#1d2026;color:#fff;padding:10px 20px}header h1{font-size:18px;margin:0}\
main{padding:16px 20px}table{border-collapse:collapse;background:#fff;margin-bottom:18px}\
td,th{border:1px solid #d5d8de;padding:4px 8px;text-align:left;vertical-align:top}\
.cache{display:flex;gap:14px;background:#fff;border:1px solid #d5d8de;padding:10px;margin-bottom:12px}\
.cache img{width:320px;height:auto;border:1px solid #d5d8de}.reason{color:#a3261d}\
#layout{display:flex;height:calc(100vh - 42px)}#canvas{flex:1;min-width:0}\
#side{width:340px;overflow:auto;padding:10px;background:#fff;border-left:1px solid #d5d8de}\
label.shape{display:grid;grid-template-columns:1fr 120px 40px;gap:6px;font-size:12px;align-items:center}";

fn head(title: &str) -> String {
    format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><link rel=\"icon\" href=\"data:,\"><title>{}</title><style>{STYLE}</style></head><body>",
        esc(title)
    )
}

/// The index: `queue` (None: not a daemon), `failures`, `caches`.
pub fn index(title: &str, queue: Option<&[QueuedJob]>, failures: &[FailedScan], caches: &[CacheEntry]) -> String {
    let mut h = head(title);
    let _ = write!(h, "<header><h1>{}</h1></header><main>", esc(title));
    if let Some(q) = queue {
        let _ = write!(h, "<h2>Queue</h2>");
        if q.is_empty() {
            h.push_str("<p id=\"queue-empty\">No job in flight.</p>");
        } else {
            h.push_str("<table id=\"queue\"><tr><th>scan</th><th>state</th><th>stage</th><th>updated</th><th>reason</th></tr>");
            for j in q {
                let _ = write!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"reason\">{}</td></tr>",
                    esc(&j.scan),
                    esc(&j.state),
                    esc(&j.stage),
                    esc(&j.updated),
                    esc(&j.error)
                );
            }
            h.push_str("</table>");
        }
    }
    let _ = write!(h, "<h2>Failures ({})</h2>", failures.len());
    if failures.is_empty() {
        h.push_str("<p>None.</p>");
    } else {
        h.push_str("<table id=\"failures\"><tr><th>scan</th><th>stage</th><th>reason</th></tr>");
        for f in failures {
            let _ = write!(
                h,
                "<tr class=\"failure\"><td>{}</td><td>{}</td><td class=\"reason\">{}</td></tr>",
                esc(&f.scan),
                esc(&f.stage),
                esc(&f.reason)
            );
        }
        h.push_str("</table>");
    }
    let _ = write!(h, "<h2>Caches ({})</h2>", caches.len());
    for c in caches {
        let link = format!("/cache/{}", url_segment(&c.name));
        let _ = write!(h, "<div class=\"cache\" data-cache=\"{}\">", esc(&c.name));
        match c.file_of_kind("preview") {
            Some(p) => {
                let _ = write!(
                    h,
                    "<a href=\"{link}\"><img alt=\"preview of {}\" src=\"/files/{}/{}\"></a>",
                    esc(&c.name),
                    url_segment(&c.name),
                    url_segment(&p)
                );
            }
            None => h.push_str("<div>(no preview.png)</div>"),
        }
        let _ = write!(h, "<div><h3><a href=\"{link}\">{}</a></h3><table>", esc(&c.name));
        let _ = write!(h, "<tr><th>shapes</th><td>{}</td></tr>", c.shape_names().len());
        for (k, v) in c.qc() {
            let _ = write!(h, "<tr><th>{}</th><td>{}</td></tr>", esc(&k), esc(&v));
        }
        h.push_str("<tr><th>files</th><td>");
        for f in &c.files {
            let _ = write!(h, "<a href=\"/files/{}/{}\">{}</a> ", url_segment(&c.name), url_segment(f), esc(f));
        }
        h.push_str("</td></tr></table></div></div>");
    }
    h.push_str("</main></body></html>");
    h
}

/// The viewer page of one cache (its glb: `glb`, a path inside the cache).
pub fn viewer(cache: &CacheEntry, glb: &str, takes: &[TakeEntry]) -> String {
    let mut h = head(&format!("{} — rigsynth", cache.name));
    let _ = write!(
        h,
        "<header><h1><a style=\"color:#9cf\" href=\"/\">rigsynth</a> / {name}</h1></header>\
<div id=\"layout\"><div id=\"canvas\"></div><div id=\"side\"><div id=\"viewer\" data-glb=\"/files/{seg}/{glb}\"></div>\
<p id=\"status\">loading…</p>\
<p><label><input type=\"checkbox\" id=\"neutral\"> neutral</label> \
<label><input type=\"checkbox\" id=\"wireframe\"> wireframe</label> \
<button id=\"reset\">all to 0</button></p>",
        name = esc(&cache.name),
        seg = url_segment(&cache.name),
        glb = url_segment(glb),
    );
    let playable: Vec<&TakeEntry> = takes.iter().filter(|t| t.glb.is_some()).collect();
    if !playable.is_empty() {
        h.push_str("<p id=\"takes\"><select id=\"take\"><option value=\"\">no take</option>");
        for t in playable {
            let _ = write!(
                h,
                "<option value=\"/takes/{seg}/{take}/{glb}\">{label} ({frames} frames, {secs:.1} s)</option>",
                seg = url_segment(&cache.name),
                take = url_segment(&t.name),
                glb = url_segment(t.glb.as_deref().unwrap_or_default()),
                label = esc(&t.name),
                frames = t.frames,
                secs = t.seconds,
            );
        }
        h.push_str(
            "</select> <button id=\"play\" disabled>play</button> \
<input type=\"range\" id=\"time\" min=\"0\" max=\"1\" step=\"0.001\" value=\"0\" disabled> <span id=\"clock\"></span></p>",
        );
    }
    h.push_str("<div id=\"shapes\"></div><table>");
    for (k, v) in cache.qc() {
        let _ = write!(h, "<tr><th>{}</th><td>{}</td></tr>", esc(&k), esc(&v));
    }
    h.push_str(
        "</table></div></div>\
<script type=\"importmap\">{\"imports\":{\"three\":\"/assets/three/build/three.module.js\",\"three/addons/\":\"/assets/three/examples/jsm/\"}}</script>\
<script type=\"module\" src=\"/assets/viewer.js\"></script></body></html>",
    );
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn user_text_is_escaped() {
        assert_eq!(esc("<a href='x'>&\"</a>"), "&lt;a href=&#39;x&#39;&gt;&amp;&quot;&lt;/a&gt;");
        let f = FailedScan {
            scan: "<script>alert(1)</script>.obj".into(),
            stage: "ingest".into(),
            reason: "bad <b>".into(),
        };
        let page = index("t", None, &[f], &[]);
        assert!(!page.contains("<script>alert"), "{page}");
        assert!(page.contains("bad &lt;b&gt;"));
    }

    #[test]
    fn url_segments_are_encoded() {
        assert_eq!(url_segment("a b/c%.glb"), "a%20b/c%25.glb");
    }
}
