//! Arrows point down: no module of the library (nor the binary's `cli`) uses a module listed
//! above it in docs/architecture.md's module table, and every module is in that table.
//! Checked on the code lines (comments skipped) for `crate::<module>` and `rigsynth::<module>`
//! paths, which is how every import in this code base is written.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Module names in the order of the table (top first).
fn table() -> Vec<String> {
    let doc = std::fs::read_to_string(root().join("docs/architecture.md")).unwrap();
    let section = doc.split("## Modules").nth(1).expect("docs/architecture.md has a Modules section");
    section
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split('`').next())
        .map(str::to_string)
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The modules `line` names after `crate::` or `rigsynth::`.
fn named(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    for prefix in ["crate::", "rigsynth::"] {
        let mut rest = line;
        while let Some(i) = rest.find(prefix) {
            let before_ok = i == 0 || !rest.as_bytes()[i - 1].is_ascii_alphanumeric() && rest.as_bytes()[i - 1] != b'_';
            rest = &rest[i + prefix.len()..];
            let end = rest.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(rest.len());
            if before_ok && end > 0 {
                out.push(&rest[..end]);
            }
        }
    }
    out
}

/// `line` with the contents of its string literals removed (messages may name modules).
fn without_strings(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let (mut inside, mut escaped) = (false, false);
    for c in line.chars() {
        if inside {
            match (escaped, c) {
                (false, '\\') => escaped = true,
                (false, '"') => inside = false,
                _ => escaped = false,
            }
        } else if c == '"' {
            inside = true;
        } else {
            out.push(c);
        }
    }
    out
}

#[test]
fn every_import_points_down_the_module_table() {
    let order = table();
    assert!(order.len() > 5, "module table not found: {order:?}");
    let rank = |m: &str| order.iter().position(|x| x == m);
    // Every library module is in the table.
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).unwrap();
    for m in lib
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';'))
    {
        assert!(
            rank(m).is_some(),
            "module `{m}` (src/lib.rs) is missing from docs/architecture.md's module table"
        );
    }
    let mut wrong = Vec::new();
    for m in &order {
        let mut files = Vec::new();
        rust_files(&root().join("src").join(m), &mut files);
        let single = root().join("src").join(format!("{m}.rs"));
        if single.exists() {
            files.push(single);
        }
        assert!(!files.is_empty(), "module `{m}` of the table has no source");
        let me = rank(m).unwrap();
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for (n, line) in text.lines().enumerate() {
                let code = line.trim_start();
                if code.starts_with("//") {
                    continue;
                }
                for other in named(&without_strings(code)) {
                    if let Some(r) = rank(other) {
                        if r < me {
                            wrong.push(format!(
                                "{}:{}: `{m}` uses `{other}`, which is above it: {}",
                                f.strip_prefix(root()).unwrap_or(&f).display(),
                                n + 1,
                                code.trim()
                            ));
                        }
                    }
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports pointing up (docs/architecture.md, Modules):\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_check_sees_an_upward_import() {
    assert_eq!(
        named("use crate::daemon::sidecar::x; let y = rigsynth::model::Model;"),
        vec!["daemon", "model"]
    );
    assert!(named("mycrate::daemon").is_empty());
    assert!(named(&without_strings(r#"#[error("see `rigsynth::register` \" crate::daemon")] x"#)).is_empty());
}
