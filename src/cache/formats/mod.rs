//! The cache formats: one file per format, each a [`CacheWriter`], all listed once in
//! [`WRITERS`].
//!
//! A writer writes its files into the cache's temporary folder (each one atomically) and
//! reports what it wrote ([`FormatReport`]): the files with their kinds (the caller hashes them
//! into the manifest's `outputs`), its timing steps (`cache.<step>` in the manifest's
//! `seconds`), and what it adds to the manifest ([`ManifestSection`], e.g. the glTF layout).
//! [`super::write_cache`] runs the requested writers in registry order and assembles the
//! manifest from their reports; a writer's error aborts the cache ([`FormatError`]).
//!
//! [`CacheFormat`] names a registry entry: the `--formats` tokens, the default set and the
//! order of formats (the registry's) all come from here.
//!
//! Adding a format: a file `formats/<format>.rs` with its writer, one `pub mod` line and one
//! entry in [`WRITERS`] here. If it adds a section to the manifest, a field in
//! [`Manifest`] (`manifest.rs`) that its [`ManifestSection`] fills. Its file kinds and section
//! go in `schemas/cache-manifest.schema.json`, its description in `docs/cache-formats.md`.

pub mod exr;
pub mod glb;
pub mod gltf;
pub mod obj;
pub mod preview;
pub mod usda;
pub mod usdc;
pub mod usdz;

use std::collections::BTreeSet;
use std::error::Error;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use super::data::CacheData;
use super::manifest::Manifest;
use super::{CacheError, CacheRequest};

/// Every cache format, in order: `outputs` in the manifest, [`CacheFormat`]'s order, the
/// accepted names in error messages.
pub static WRITERS: &[&dyn CacheWriter] = &[
    &glb::GlbWriter,
    &gltf::GltfWriter,
    &usda::UsdaWriter,
    &usdc::UsdcWriter,
    &exr::ExrWriter,
    &obj::ObjWriter,
    &preview::PreviewWriter,
    &usdz::UsdzWriter,
];

const _: () = assert!(WRITERS.len() <= u8::MAX as usize, "CacheFormat indexes WRITERS with a u8");

/// Any writer's error: its message names the file and what is wrong.
pub type BoxError = Box<dyn Error + Send + Sync>;

/// One cache format: its name on the command line and what writes its files.
pub trait CacheWriter: Sync {
    /// The `--formats` token, lowercase (also the timing step `cache.<name>` when the writer
    /// reports no steps of its own).
    fn name(&self) -> &'static str;

    /// Other accepted tokens, lowercase (e.g. `usd` for `usda`).
    fn aliases(&self) -> &'static [&'static str] {
        &[]
    }

    /// One line: the files this format writes.
    fn description(&self) -> &'static str;

    /// Whether the format is in the default set ([`CacheFormat::default_set`]).
    fn in_default_set(&self) -> bool;

    /// Writes this format's files of `data` into `dir` (the cache's temporary folder; paths in
    /// the report are relative to it) and reports them. Every file is written atomically; on an
    /// error the caller removes the whole folder.
    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError>;
}

/// A file a writer wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WrittenFile {
    /// Path relative to the cache folder, `/`-separated (the manifest's `outputs[].path`).
    pub path: String,
    /// What it is (the manifest's `outputs[].kind`, e.g. `glb`, `gltf-bin`, `vat-exr`).
    pub kind: &'static str,
}

impl WrittenFile {
    /// The file `path` (relative, `/`-separated) of kind `kind`.
    pub fn new(path: impl Into<String>, kind: &'static str) -> WrittenFile {
        WrittenFile { path: path.into(), kind }
    }
}

/// What a writer wrote, for the manifest.
#[derive(Debug, Default)]
pub struct FormatReport {
    /// The files, in the order they are listed in the manifest.
    pub files: Vec<WrittenFile>,
    /// Timing steps `(step, seconds)`, recorded as `cache.<step>`. Empty: the whole write is
    /// recorded as `cache.<name>`.
    pub steps: Vec<(&'static str, f64)>,
    /// What the format adds to the manifest, if anything.
    pub section: Option<Box<dyn ManifestSection>>,
}

/// A format's part of the manifest (its layout section, per-expression file names, …), put in
/// place once the manifest is assembled. Sections are recorded in registry order, so when two
/// formats fill the same field (glb and gltf both record the glTF layout) the later one stays.
pub trait ManifestSection: fmt::Debug + Send {
    /// Records this section in `manifest`.
    fn record(self: Box<Self>, manifest: &mut Manifest);
}

/// A format's writer failed. Displays as the writer's error (which names the file and what is
/// wrong), and its source is that error's source.
#[derive(Debug)]
pub struct FormatError {
    /// The format whose writer failed.
    pub format: CacheFormat,
    /// The writer's error.
    pub error: BoxError,
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.error.fmt(f)
    }
}

impl Error for FormatError {
    fn source(&self) -> Option<&(dyn Error + 'static)> {
        self.error.source()
    }
}

/// A file format a cache can contain: an entry of [`WRITERS`]. The manifest is always written.
/// Ordered as the registry.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CacheFormat(u8);

impl CacheFormat {
    /// Every format, in registry order.
    pub const ALL: [CacheFormat; WRITERS.len()] = {
        let mut all = [CacheFormat(0); WRITERS.len()];
        let mut i = 0;
        while i < all.len() {
            all[i] = CacheFormat(i as u8);
            i += 1;
        }
        all
    };

    /// The format's writer.
    pub fn writer(self) -> &'static dyn CacheWriter {
        WRITERS[self.0 as usize]
    }

    /// The name used in lists: `glb`, `gltf`, `usda`, `exr`, `obj`, `preview`.
    pub fn name(self) -> &'static str {
        self.writer().name()
    }

    /// One line: the files the format writes.
    pub fn description(self) -> &'static str {
        self.writer().description()
    }

    /// Parses one name or alias, case-insensitive, blanks around it ignored (`usd` for `usda`
    /// and `png` for `preview` too).
    pub fn parse(s: &str) -> Option<CacheFormat> {
        let s = s.trim().to_ascii_lowercase();
        CacheFormat::ALL.into_iter().find(|f| {
            let w = f.writer();
            w.name() == s || w.aliases().contains(&s.as_str())
        })
    }

    /// The default set: glb, usda, exr, preview (and the manifest, always).
    pub fn default_set() -> BTreeSet<CacheFormat> {
        CacheFormat::ALL.into_iter().filter(|f| f.writer().in_default_set()).collect()
    }

    /// Parses a comma-separated list such as `glb,usda,obj`. Blanks around items and empty
    /// items are ignored; `manifest` is accepted (it is always written), `default` stands for
    /// [`CacheFormat::default_set`] and `all` for every format. An unknown item is an error.
    pub fn parse_list(list: &str) -> Result<BTreeSet<CacheFormat>, CacheError> {
        let mut out = BTreeSet::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match item.to_ascii_lowercase().as_str() {
                "manifest" => {}
                "default" => out.extend(CacheFormat::default_set()),
                "all" => out.extend(CacheFormat::ALL),
                _ => {
                    out.insert(CacheFormat::parse(item).ok_or_else(|| CacheError::UnknownFormat(item.to_string()))?);
                }
            }
        }
        Ok(out)
    }

    /// The accepted names for messages: `glb, gltf, usda, exr, obj or preview`.
    pub fn accepted_names() -> String {
        let names: Vec<&str> = CacheFormat::ALL.iter().map(|f| f.name()).collect();
        match names.split_last() {
            None => String::new(),
            Some((last, [])) => last.to_string(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        }
    }
}

impl FromStr for CacheFormat {
    type Err = CacheError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CacheFormat::parse(s).ok_or_else(|| CacheError::UnknownFormat(s.to_string()))
    }
}

impl fmt::Display for CacheFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl fmt::Debug for CacheFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("CacheFormat").field(&self.name()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(names: &[&str]) -> BTreeSet<CacheFormat> {
        names.iter().map(|n| CacheFormat::parse(n).unwrap()).collect()
    }

    #[test]
    fn format_lists() {
        assert_eq!(CacheFormat::parse_list("glb, usda,exr").unwrap(), set(&["glb", "usda", "exr"]));
        assert_eq!(CacheFormat::parse_list("default").unwrap(), CacheFormat::default_set());
        assert_eq!(CacheFormat::default_set(), set(&["glb", "usda", "exr", "preview"]));
        assert_eq!(CacheFormat::parse_list("manifest").unwrap(), BTreeSet::new());
        assert_eq!(CacheFormat::parse_list("all").unwrap().len(), 8);
        assert_eq!(CacheFormat::parse_list("GLB,,png").unwrap(), set(&["glb", "preview"]));
        assert_eq!(CacheFormat::parse(" USD "), CacheFormat::parse("usdc"));
        assert!(matches!(CacheFormat::parse_list("glb,fbx"), Err(CacheError::UnknownFormat(f)) if f == "fbx"));
        for f in CacheFormat::ALL {
            assert_eq!(f.name().parse::<CacheFormat>().unwrap(), f);
            assert_eq!(f.to_string(), f.name());
        }
        assert_eq!(
            CacheFormat::ALL.map(CacheFormat::name),
            ["glb", "gltf", "usda", "usdc", "exr", "obj", "preview", "usdz"],
            "the CLI tokens, in order"
        );
    }

    #[test]
    fn unknown_format_message_lists_the_accepted_names() {
        assert_eq!(
            CacheError::UnknownFormat("fbx".into()).to_string(),
            "unknown cache format \"fbx\" (expected glb, gltf, usda, usdc, exr, obj, preview or usdz)"
        );
    }

    #[test]
    fn names_and_aliases_are_unique_lowercase_and_not_list_words() {
        let mut seen = BTreeSet::new();
        for w in WRITERS {
            for n in std::iter::once(w.name()).chain(w.aliases().iter().copied()) {
                assert_eq!(n, n.trim().to_ascii_lowercase(), "{n:?}");
                assert!(!["manifest", "default", "all", ""].contains(&n), "{n:?} is a list word");
                assert!(seen.insert(n), "{n:?} names two formats");
            }
            assert!(!w.description().is_empty() && !w.description().contains('\n'));
        }
    }
}
