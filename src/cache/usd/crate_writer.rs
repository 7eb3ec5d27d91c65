//! A writer of OpenUSD's binary crate file (`.usdc`), version 0.8.0.
//!
//! Written here because no Rust crate writes a crate file usd-core accepts (see issue 18); the
//! specification is OpenUSD's `pxr/usd/usd/crateFile.cpp` (v24.08), which this follows for the
//! parts a blend-shape stage uses. Layout of the file:
//!
//! ```text
//! bootstrap (88 bytes)  "PXR-USDC", version 0.8.0, u64 offset of the table of contents
//! values                every value that does not fit in its 48-bit ValueRep, as packed
//! TOKENS                u64 count, u64 bytes, u64 compressed bytes, LZ4 of the NUL-ended tokens
//! STRINGS               u64 count, u32 token index each
//! FIELDS                u64 count, compressed u32 token indices, LZ4 of the u64 ValueReps
//! FIELDSETS             u64 count, compressed u32 field indices (each set ends with !0)
//! PATHS                 u64 count, u64 count, compressed path indices, element tokens
//!                       (negative: a property), jumps (−2 leaf, −1 child only, 0 sibling
//!                       only, k > 0: sibling k entries on, after the child's subtree)
//! SPECS                 u64 count, compressed path indices, field-set indices, spec types
//! table of contents     u64 count, per section: 16-byte name, i64 start, i64 size
//! ```
//!
//! A ValueRep is a `u64`: bit 63 array, 62 inlined, 61 compressed, bits 48–55 the type (the
//! `crateDataTypes.h` numbers, [`ty`]), bits 0–47 the payload (the inlined value or the file
//! offset of the packed one). What is inlined and how each type is packed follows OpenUSD:
//! bools, ints, tokens, strings (by index), specifiers and variabilities always; doubles that
//! are exact `f32`s and matrices that are integer diagonals when they can be. Int arrays of 16
//! or more are integer-compressed, float arrays of integers too (`'i'` code); other arrays are
//! raw little-endian behind a `u64` count, 8-byte aligned. Time samples are packed as OpenUSD
//! does (times as a double vector, then the values' reps). Structural sections use the
//! compressions of [`super::compression`].
//!
//! The writer streams: values are written as their specs are added, only the structural
//! tables (tokens, fields, paths, specs) are held until [`CrateWriter::finish`].

use std::collections::HashMap;
use std::io::{self, Seek, SeekFrom, Write};

use super::compression::{compress_i32, compress_u32, fast_compress};

/// The crate version written (OpenUSD's default for new files).
pub const VERSION: [u8; 3] = [0, 8, 0];

/// ValueRep type numbers (`crateDataTypes.h`).
pub mod ty {
    /// `bool`.
    pub const BOOL: u8 = 1;
    /// `int`.
    pub const INT: u8 = 3;
    /// `float`.
    pub const FLOAT: u8 = 8;
    /// `double`.
    pub const DOUBLE: u8 = 9;
    /// `std::string`.
    pub const STRING: u8 = 10;
    /// `TfToken`.
    pub const TOKEN: u8 = 11;
    /// `GfMatrix4d`.
    pub const MATRIX4D: u8 = 15;
    /// `GfVec2f`.
    pub const VEC2F: u8 = 20;
    /// `GfVec3f`.
    pub const VEC3F: u8 = 24;
    /// `VtDictionary`.
    pub const DICTIONARY: u8 = 31;
    /// `SdfTokenListOp`.
    pub const TOKEN_LIST_OP: u8 = 32;
    /// `SdfPathListOp`.
    pub const PATH_LIST_OP: u8 = 34;
    /// `std::vector<TfToken>`.
    pub const TOKEN_VECTOR: u8 = 41;
    /// `SdfSpecifier`.
    pub const SPECIFIER: u8 = 42;
    /// `SdfVariability`.
    pub const VARIABILITY: u8 = 44;
    /// `TimeSamples`.
    pub const TIME_SAMPLES: u8 = 46;
    /// `std::vector<double>`.
    pub const DOUBLE_VECTOR: u8 = 48;
}

const ARRAY_BIT: u64 = 1 << 63;
const INLINED_BIT: u64 = 1 << 62;
const COMPRESSED_BIT: u64 = 1 << 61;
const PAYLOAD_MASK: u64 = (1 << 48) - 1;

/// Arrays shorter than this are never compressed (OpenUSD's `MinCompressedArraySize`).
const MIN_COMPRESSED_ARRAY: usize = 16;

/// Sdf spec types (`SdfSpecType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum SpecType {
    /// An attribute.
    Attribute = 1,
    /// A prim.
    Prim = 6,
    /// The layer's pseudo-root `/`.
    PseudoRoot = 7,
    /// A relationship.
    Relationship = 8,
}

/// `SdfSpecifier`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Specifier {
    /// `def`.
    Def = 0,
}

/// `SdfVariability`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Variability {
    /// Varying (may be time-sampled).
    Varying = 0,
    /// Uniform (`uniform`, relationships).
    Uniform = 1,
}

/// A field's value: the Sdf value types a blend-shape stage uses.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// `int`.
    Int(i32),
    /// `double`.
    Double(f64),
    /// A `TfToken`.
    Token(String),
    /// A `std::string`.
    String(String),
    /// `SdfSpecifier`.
    Specifier(Specifier),
    /// `SdfVariability`.
    Variability(Variability),
    /// `std::vector<TfToken>` (e.g. `primChildren`, `properties`).
    TokenVector(Vec<String>),
    /// `SdfTokenListOp` with only prepended items (`prepend apiSchemas = [...]`).
    TokenPrepend(Vec<String>),
    /// `SdfPathListOp` with explicit items (a relationship's `targetPaths`).
    PathsExplicit(Vec<String>),
    /// `VtDictionary`, keys in order.
    Dictionary(Vec<(String, Value)>),
    /// `GfMatrix4d`, row-major.
    Matrix4d([f64; 16]),
    /// `VtArray<GfMatrix4d>`, row-major.
    Matrix4dArray(Vec<[f64; 16]>),
    /// `VtArray<TfToken>`.
    TokenArray(Vec<String>),
    /// `VtArray<int>`.
    IntArray(Vec<i32>),
    /// `VtArray<float>`.
    FloatArray(Vec<f32>),
    /// `VtArray<GfVec2f>`.
    Vec2fArray(Vec<[f32; 2]>),
    /// `VtArray<GfVec3f>` (points, normals, vectors).
    Vec3fArray(Vec<[f32; 3]>),
    /// `SdfTimeSampleMap`: (time, value), times increasing.
    TimeSamples(Vec<(f64, Value)>),
}

/// A node of the path tree: its parent, its element's token, whether it is a property.
struct PathNode {
    element: u32,
    is_property: bool,
    children: Vec<u32>,
}

/// Writes a crate file to `W` as specs are added; [`CrateWriter::finish`] writes the
/// structural sections and the bootstrap.
pub struct CrateWriter<W: Write + Seek> {
    w: W,
    pos: u64,
    tokens: Vec<String>,
    token_index: HashMap<String, u32>,
    strings: Vec<u32>,
    string_index: HashMap<String, u32>,
    fields: Vec<(u32, u64)>,
    field_sets: Vec<u32>,
    paths: Vec<PathNode>,
    path_index: HashMap<String, u32>,
    specs: Vec<(u32, u32, u32)>,
}

fn rep(ty: u8, payload: u64) -> u64 {
    (u64::from(ty) << 48) | (payload & PAYLOAD_MASK)
}

fn inlined(ty: u8, payload: u32) -> u64 {
    rep(ty, u64::from(payload)) | INLINED_BIT
}

fn bad_path(path: &str) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, format!("not an absolute USD path: {path:?}"))
}

impl<W: Write + Seek> CrateWriter<W> {
    /// Starts a crate file at the current position of `w` (which must be 0), leaving room for
    /// the bootstrap.
    pub fn new(mut w: W) -> io::Result<CrateWriter<W>> {
        w.write_all(&[0u8; 88])?;
        let mut cw = CrateWriter {
            w,
            pos: 88,
            tokens: Vec::new(),
            token_index: HashMap::new(),
            strings: Vec::new(),
            string_index: HashMap::new(),
            fields: Vec::new(),
            field_sets: Vec::new(),
            paths: Vec::new(),
            path_index: HashMap::new(),
            specs: Vec::new(),
        };
        // Token 0 is the root's (unused) element, so no property's name has index 0 (whose
        // sign could not say "property").
        cw.token("");
        cw.paths.push(PathNode {
            element: 0,
            is_property: false,
            children: Vec::new(),
        });
        cw.path_index.insert("/".to_string(), 0);
        Ok(cw)
    }

    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.w.write_all(bytes)?;
        self.pos += bytes.len() as u64;
        Ok(())
    }

    fn put_u64(&mut self, v: u64) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }

    fn put_u32(&mut self, v: u32) -> io::Result<()> {
        self.put(&v.to_le_bytes())
    }

    fn align8(&mut self) -> io::Result<()> {
        let pad = (8 - self.pos % 8) % 8;
        self.put(&[0u8; 8][..pad as usize])
    }

    fn token(&mut self, s: &str) -> u32 {
        if let Some(&i) = self.token_index.get(s) {
            return i;
        }
        let i = self.tokens.len() as u32;
        self.tokens.push(s.to_string());
        self.token_index.insert(s.to_string(), i);
        i
    }

    fn string(&mut self, s: &str) -> u32 {
        if let Some(&i) = self.string_index.get(s) {
            return i;
        }
        let t = self.token(s);
        let i = self.strings.len() as u32;
        self.strings.push(t);
        self.string_index.insert(s.to_string(), i);
        i
    }

    /// The index of `path` (`/A/B`, `/A/B.prop:name`), adding it and its ancestors.
    fn path(&mut self, path: &str) -> io::Result<u32> {
        if let Some(&i) = self.path_index.get(path) {
            return Ok(i);
        }
        let (parent, element, is_property) = match path.rfind('.') {
            Some(dot) => (&path[..dot], &path[dot + 1..], true),
            None => match path.rfind('/') {
                Some(0) => ("/", &path[1..], false),
                Some(slash) => (&path[..slash], &path[slash + 1..], false),
                None => return Err(bad_path(path)),
            },
        };
        if element.is_empty() || !path.starts_with('/') || (is_property && parent.contains('.')) {
            return Err(bad_path(path));
        }
        let parent = self.path(parent)?;
        let element = self.token(element);
        let i = self.paths.len() as u32;
        self.paths.push(PathNode {
            element,
            is_property,
            children: Vec::new(),
        });
        self.paths[parent as usize].children.push(i);
        self.path_index.insert(path.to_string(), i);
        Ok(i)
    }

    /// Packs `value` (writing what does not fit in the rep) and returns its ValueRep.
    fn pack(&mut self, value: &Value) -> io::Result<u64> {
        Ok(match value {
            Value::Bool(b) => inlined(ty::BOOL, u32::from(*b)),
            Value::Int(i) => inlined(ty::INT, *i as u32),
            Value::Double(d) => {
                let f = *d as f32;
                if f64::from(f) == *d {
                    inlined(ty::DOUBLE, f.to_bits())
                } else {
                    let r = rep(ty::DOUBLE, self.pos);
                    self.put(&d.to_le_bytes())?;
                    r
                }
            }
            Value::Token(s) => inlined(ty::TOKEN, self.token(s)),
            Value::String(s) => inlined(ty::STRING, self.string(s)),
            Value::Specifier(s) => inlined(ty::SPECIFIER, *s as u32),
            Value::Variability(v) => inlined(ty::VARIABILITY, *v as u32),
            Value::TokenVector(items) => {
                let ids: Vec<u32> = items.iter().map(|s| self.token(s)).collect();
                let r = rep(ty::TOKEN_VECTOR, self.pos);
                self.put_u64(ids.len() as u64)?;
                self.put(bytemuck::cast_slice(&ids))?;
                r
            }
            Value::TokenPrepend(items) => {
                let ids: Vec<u32> = items.iter().map(|s| self.token(s)).collect();
                let r = rep(ty::TOKEN_LIST_OP, self.pos);
                self.put(&[if ids.is_empty() { 0 } else { 1 << 5 }])?;
                if !ids.is_empty() {
                    self.put_u64(ids.len() as u64)?;
                    self.put(bytemuck::cast_slice(&ids))?;
                }
                r
            }
            Value::PathsExplicit(items) => {
                let ids = items.iter().map(|p| self.path(p)).collect::<io::Result<Vec<u32>>>()?;
                let r = rep(ty::PATH_LIST_OP, self.pos);
                // IsExplicit, and HasExplicitItems when there are some.
                self.put(&[if ids.is_empty() { 1 } else { 1 | 1 << 1 }])?;
                if !ids.is_empty() {
                    self.put_u64(ids.len() as u64)?;
                    self.put(bytemuck::cast_slice(&ids))?;
                }
                r
            }
            Value::Dictionary(entries) => {
                if entries.is_empty() {
                    return Ok(inlined(ty::DICTIONARY, 0));
                }
                // Nested values first, so each entry's forward jump is 8 (straight to its rep).
                let mut packed = Vec::with_capacity(entries.len());
                for (key, v) in entries {
                    let k = self.string(key);
                    packed.push((k, self.pack(v)?));
                }
                let r = rep(ty::DICTIONARY, self.pos);
                self.put_u64(packed.len() as u64)?;
                for (k, vrep) in packed {
                    self.put_u32(k)?;
                    self.put(&8i64.to_le_bytes())?;
                    self.put_u64(vrep)?;
                }
                r
            }
            Value::Matrix4d(m) => {
                let diagonal = (0..16).all(|k| k % 5 == 0 || m[k] == 0.0);
                let diag: Vec<Option<i8>> = (0..4)
                    .map(|i| {
                        let x = m[5 * i];
                        (x.fract() == 0.0 && (-128.0..=127.0).contains(&x)).then_some(x as i8)
                    })
                    .collect();
                if diagonal && diag.iter().all(Option::is_some) {
                    let b: Vec<u8> = diag.iter().map(|d| d.unwrap_or(0) as u8).collect();
                    inlined(ty::MATRIX4D, u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                } else {
                    let r = rep(ty::MATRIX4D, self.pos);
                    self.put(bytemuck::cast_slice(m))?;
                    r
                }
            }
            Value::Matrix4dArray(ms) => self.raw_array(ty::MATRIX4D, ms.len(), bytemuck::cast_slice(ms))?,
            Value::Vec2fArray(vs) => self.raw_array(ty::VEC2F, vs.len(), bytemuck::cast_slice(vs))?,
            Value::Vec3fArray(vs) => self.raw_array(ty::VEC3F, vs.len(), bytemuck::cast_slice(vs))?,
            Value::TokenArray(items) => {
                let ids: Vec<u32> = items.iter().map(|s| self.token(s)).collect();
                self.raw_array(ty::TOKEN, ids.len(), bytemuck::cast_slice(&ids))?
            }
            Value::IntArray(v) => {
                if v.is_empty() {
                    return Ok(rep(ty::INT, 0) | ARRAY_BIT);
                }
                let r = rep(ty::INT, self.pos) | ARRAY_BIT;
                self.put_u64(v.len() as u64)?;
                if v.len() < MIN_COMPRESSED_ARRAY {
                    self.put(bytemuck::cast_slice(v))?;
                    r
                } else {
                    let c = compress_i32(v);
                    self.put_u64(c.len() as u64)?;
                    self.put(&c)?;
                    r | COMPRESSED_BIT
                }
            }
            Value::FloatArray(v) => {
                let integral = |x: &f32| x.fract() == 0.0 && (-2_147_483_648.0..2_147_483_648.0).contains(x);
                if v.len() >= MIN_COMPRESSED_ARRAY && v.iter().all(integral) {
                    let r = rep(ty::FLOAT, self.pos) | ARRAY_BIT | COMPRESSED_BIT;
                    self.put_u64(v.len() as u64)?;
                    self.put(b"i")?;
                    let ints: Vec<i32> = v.iter().map(|&x| x as i32).collect();
                    let c = compress_i32(&ints);
                    self.put_u64(c.len() as u64)?;
                    self.put(&c)?;
                    r
                } else {
                    self.raw_array(ty::FLOAT, v.len(), bytemuck::cast_slice(v))?
                }
            }
            Value::TimeSamples(samples) => {
                // The values first (OpenUSD packs sample values before the map), then the times
                // as a double vector nested behind the first jump, then the values' reps.
                let mut reps = Vec::with_capacity(samples.len());
                for (_, v) in samples {
                    reps.push(self.pack(v)?);
                }
                let r = rep(ty::TIME_SAMPLES, self.pos);
                self.put(&(16 + 8 * samples.len() as i64).to_le_bytes())?;
                let times_rep = rep(ty::DOUBLE_VECTOR, self.pos);
                self.put_u64(samples.len() as u64)?;
                for (t, _) in samples {
                    self.put(&t.to_le_bytes())?;
                }
                self.put_u64(times_rep)?;
                self.put(&8i64.to_le_bytes())?;
                self.put_u64(reps.len() as u64)?;
                self.put(bytemuck::cast_slice(&reps))?;
                r
            }
        })
    }

    /// An uncompressed array: 8-byte aligned, `u64` count, the elements' bytes.
    fn raw_array(&mut self, ty: u8, len: usize, bytes: &[u8]) -> io::Result<u64> {
        if len == 0 {
            return Ok(rep(ty, 0) | ARRAY_BIT);
        }
        self.align8()?;
        let r = rep(ty, self.pos) | ARRAY_BIT;
        self.put_u64(len as u64)?;
        self.put(bytes)?;
        Ok(r)
    }

    /// Adds the spec at `path` of type `spec_type` with `fields` (name, value), in order.
    pub fn spec(&mut self, path: &str, spec_type: SpecType, fields: &[(&str, Value)]) -> io::Result<()> {
        let p = self.path(path)?;
        let set = self.field_sets.len() as u32;
        for (name, value) in fields {
            let t = self.token(name);
            let r = self.pack(value)?;
            self.field_sets.push(self.fields.len() as u32);
            self.fields.push((t, r));
        }
        self.field_sets.push(u32::MAX);
        self.specs.push((p, set, spec_type as u32));
        Ok(())
    }

    /// The paths in depth-first order as (path index, element token (negative for a property),
    /// jump).
    fn path_tree(&self) -> (Vec<u32>, Vec<i32>, Vec<i32>) {
        let n = self.paths.len();
        let (mut idx, mut tok, mut jump) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        // (node, has a next sibling) in visiting order; the jump of a node with both a child and
        // a sibling is patched once its subtree is written.
        fn visit(tree: &[PathNode], node: u32, has_sibling: bool, out: &mut (&mut Vec<u32>, &mut Vec<i32>, &mut Vec<i32>)) {
            let me = out.0.len();
            let n = &tree[node as usize];
            out.0.push(node);
            out.1.push(if n.is_property { -(n.element as i32) } else { n.element as i32 });
            out.2.push(0);
            let has_child = !n.children.is_empty();
            for (k, &c) in n.children.iter().enumerate() {
                visit(tree, c, k + 1 < n.children.len(), out);
            }
            out.2[me] = match (has_child, has_sibling) {
                (true, true) => (out.0.len() - me) as i32,
                (false, true) => 0,
                (true, false) => -1,
                (false, false) => -2,
            };
        }
        visit(&self.paths, 0, false, &mut (&mut idx, &mut tok, &mut jump));
        (idx, tok, jump)
    }

    fn compressed(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.put_u64(bytes.len() as u64)?;
        self.put(bytes)
    }

    /// Writes the structural sections, the table of contents and the bootstrap; returns the
    /// writer and the file's size in bytes.
    pub fn finish(mut self) -> io::Result<(W, u64)> {
        let mut toc: Vec<(&'static str, u64, u64)> = Vec::new();

        let start = self.pos;
        let mut raw = Vec::new();
        for t in &self.tokens {
            raw.extend_from_slice(t.as_bytes());
            raw.push(0);
        }
        self.put_u64(self.tokens.len() as u64)?;
        self.put_u64(raw.len() as u64)?;
        self.compressed(&fast_compress(&raw))?;
        toc.push(("TOKENS", start, self.pos - start));

        let start = self.pos;
        let strings = std::mem::take(&mut self.strings);
        self.put_u64(strings.len() as u64)?;
        self.put(bytemuck::cast_slice(&strings))?;
        toc.push(("STRINGS", start, self.pos - start));

        let start = self.pos;
        let fields = std::mem::take(&mut self.fields);
        self.put_u64(fields.len() as u64)?;
        let names: Vec<u32> = fields.iter().map(|f| f.0).collect();
        self.compressed(&compress_u32(&names))?;
        let reps: Vec<u64> = fields.iter().map(|f| f.1).collect();
        self.compressed(&fast_compress(bytemuck::cast_slice(&reps)))?;
        toc.push(("FIELDS", start, self.pos - start));

        let start = self.pos;
        let sets = std::mem::take(&mut self.field_sets);
        self.put_u64(sets.len() as u64)?;
        self.compressed(&compress_u32(&sets))?;
        toc.push(("FIELDSETS", start, self.pos - start));

        let start = self.pos;
        let (idx, tok, jump) = self.path_tree();
        self.put_u64(self.paths.len() as u64)?;
        self.put_u64(idx.len() as u64)?;
        self.compressed(&compress_u32(&idx))?;
        self.compressed(&compress_i32(&tok))?;
        self.compressed(&compress_i32(&jump))?;
        toc.push(("PATHS", start, self.pos - start));

        let start = self.pos;
        let specs = std::mem::take(&mut self.specs);
        self.put_u64(specs.len() as u64)?;
        let col = |k: usize| -> Vec<u32> {
            specs
                .iter()
                .map(|s| match k {
                    0 => s.0,
                    1 => s.1,
                    _ => s.2,
                })
                .collect()
        };
        for k in 0..3 {
            self.compressed(&compress_u32(&col(k)))?;
        }
        toc.push(("SPECS", start, self.pos - start));

        let toc_offset = self.pos;
        self.put_u64(toc.len() as u64)?;
        for (name, start, size) in &toc {
            let mut n = [0u8; 16];
            n[..name.len()].copy_from_slice(name.as_bytes());
            self.put(&n)?;
            self.put(&start.to_le_bytes())?;
            self.put(&size.to_le_bytes())?;
        }
        let size = self.pos;

        let mut boot = [0u8; 88];
        boot[..8].copy_from_slice(b"PXR-USDC");
        boot[8..11].copy_from_slice(&VERSION);
        boot[16..24].copy_from_slice(&toc_offset.to_le_bytes());
        self.w.seek(SeekFrom::Start(0))?;
        self.w.write_all(&boot)?;
        self.w.seek(SeekFrom::Start(size))?;
        Ok((self.w, size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn paths_are_a_depth_first_tree_with_jumps() {
        let mut cw = CrateWriter::new(Cursor::new(Vec::new())).unwrap();
        for p in ["/A", "/A.x", "/A/B", "/A/B.y:z", "/C"] {
            cw.path(p).unwrap();
        }
        let (idx, tok, jump) = cw.path_tree();
        // / → A (child, sibling C) → A.x (sibling) → B (child) → B.y:z (leaf); C (leaf).
        assert_eq!(idx, [0, 1, 2, 3, 4, 5]);
        assert!(tok[2] < 0 && tok[4] < 0 && tok[1] > 0 && tok[3] > 0);
        assert_eq!(jump, [-1, 4, 0, -1, -2, -2]);
        assert!(cw.path("A/B").is_err());
        assert!(cw.path("/A.x.y").is_err());
    }

    #[test]
    fn values_inline_as_openusd_does() {
        let mut cw = CrateWriter::new(Cursor::new(Vec::new())).unwrap();
        assert_eq!(
            cw.pack(&Value::Double(24.0)).unwrap(),
            INLINED_BIT | (9u64 << 48) | 24f32.to_bits() as u64
        );
        let r = cw.pack(&Value::Double(0.001)).unwrap();
        assert_eq!(r & INLINED_BIT, 0);
        let mut id = [0.0; 16];
        for i in 0..4 {
            id[5 * i] = 1.0;
        }
        assert_eq!(cw.pack(&Value::Matrix4d(id)).unwrap(), INLINED_BIT | (15u64 << 48) | 0x0101_0101);
        let r = cw.pack(&Value::IntArray((0..100).collect())).unwrap();
        assert_ne!(r & COMPRESSED_BIT, 0);
        assert_ne!(r & ARRAY_BIT, 0);
    }

    #[test]
    fn the_bootstrap_points_at_the_table_of_contents() {
        let mut cw = CrateWriter::new(Cursor::new(Vec::new())).unwrap();
        cw.spec("/", SpecType::PseudoRoot, &[("primChildren", Value::TokenVector(vec!["A".into()]))])
            .unwrap();
        cw.spec("/A", SpecType::Prim, &[("specifier", Value::Specifier(Specifier::Def))])
            .unwrap();
        let (cur, size) = cw.finish().unwrap();
        let bytes = cur.into_inner();
        assert_eq!(bytes.len() as u64, size);
        assert_eq!(&bytes[..8], b"PXR-USDC");
        assert_eq!(&bytes[8..11], &VERSION);
        let toc = u64::from_le_bytes(bytes[16..24].try_into().unwrap()) as usize;
        assert_eq!(u64::from_le_bytes(bytes[toc..toc + 8].try_into().unwrap()), 6);
        assert_eq!(&bytes[toc + 8..toc + 14], b"TOKENS");
        assert_eq!(size as usize, toc + 8 + 6 * 32);
    }
}
