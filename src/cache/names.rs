//! Names on disk: checking a cache name, and file names for per-expression files.
//!
//! A cache name becomes a folder and file names (`OUT/<name>/<name>.glb`), so it must be a
//! single, visible path component. Expression names are free text (they pass through unchanged
//! into glTF and the manifest); for `shapes/<expr>.obj` they are made safe and unique.

use std::collections::HashSet;

/// Longest cache or shape file name, in bytes (file systems allow 255; suffixes need room).
pub const MAX_NAME_BYTES: usize = 200;

/// Checks that `name` can name a cache folder: not empty, at most [`MAX_NAME_BYTES`] bytes, no
/// `/`, `\`, control characters or leading `.`. Returns why not.
pub fn check_cache_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() {
        return Err("it is empty");
    }
    if name.len() > MAX_NAME_BYTES {
        return Err("it is longer than 200 bytes");
    }
    if name.starts_with('.') {
        return Err("it starts with '.'");
    }
    if name.chars().any(|c| c == '/' || c == '\\' || c.is_control()) {
        return Err("it contains '/', '\\' or a control character");
    }
    Ok(())
}

/// `name` made a safe file stem: characters that are not portable in file names
/// (`/ \ : * ? " < > |` and control characters) become `_`, a leading `.` becomes `_`, the
/// empty name becomes `_`, and it is cut to [`MAX_NAME_BYTES`] bytes.
pub fn file_stem(name: &str) -> String {
    let mut out = String::new();
    for c in name.chars() {
        let c = if c.is_control() || "/\\:*?\"<>|".contains(c) { '_' } else { c };
        if out.len() + c.len_utf8() > MAX_NAME_BYTES {
            break;
        }
        out.push(c);
    }
    if out.is_empty() {
        out.push('_');
    }
    if out.starts_with('.') {
        out.replace_range(0..1, "_");
    }
    out
}

/// [`file_stem`] of every name, unique even on case-insensitive file systems: a stem already
/// taken (ignoring case) gets the first free suffix `_2`, `_3`, ….
pub fn unique_file_stems(names: &[String]) -> Vec<String> {
    let mut taken: HashSet<String> = HashSet::new();
    names
        .iter()
        .map(|n| {
            let base = file_stem(n);
            let mut candidate = base.clone();
            let mut k = 2;
            while taken.contains(&candidate.to_lowercase()) {
                candidate = format!("{base}_{k}");
                k += 1;
            }
            taken.insert(candidate.to_lowercase());
            candidate
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_names() {
        assert!(check_cache_name("anna_01").is_ok());
        assert!(check_cache_name("my rig é").is_ok());
        for bad in ["", ".hidden", "a/b", "a\\b", "a\nb", &"x".repeat(201)] {
            assert!(check_cache_name(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn file_stems_are_safe_and_unique() {
        let names: Vec<String> = ["jawOpen", "a/b", "A_B", "", ".x", "JAWOPEN"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(unique_file_stems(&names), ["jawOpen", "a_b", "A_B_2", "_", "_x", "JAWOPEN_2"]);
        assert!(file_stem(&"é".repeat(300)).len() <= MAX_NAME_BYTES);
    }
}
