//! Reading and validating a dataset folder. Validation collects *every* problem, each with the
//! file it concerns, so `dataset check` can list them all at once.

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::dataset::format::{DatasetJson, PatchesJson, PATCHES_FORMAT};
use crate::dataset::{Dataset, Units, DATASET_FORMAT};
use crate::mesh::io::obj::{parse_obj_vertices, vertex_head_len};
use crate::mesh::io::{parse_mesh, read_file, read_mesh, MeshFormat};
use crate::mesh::Mesh;
use crate::mesh::MeshError;

/// One thing wrong with a dataset, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// The file concerned.
    pub file: PathBuf,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.message)
    }
}

/// Errors of [`load_dataset`].
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The folder could not be read as a dataset, or something in it is wrong; every problem
    /// found is listed.
    #[error("{dir}: the dataset has {} problem(s):\n{}", problems.len(), problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid {
        /// The dataset folder, as given.
        dir: PathBuf,
        /// Every problem found, each with its file (at least one).
        problems: Vec<Problem>,
    },
}

/// The outcome of checking a dataset: the dataset when it could be read at all, and every problem.
#[derive(Debug)]
pub struct CheckOutcome {
    /// The dataset (in mm) when `dataset.json` and the template could be read, even if problems
    /// were found in the shapes, landmarks or patches (those shapes are left zero); `None`
    /// otherwise.
    pub dataset: Option<Dataset>,
    /// Every problem found, in a deterministic order; empty: the dataset is valid.
    pub problems: Vec<Problem>,
}

/// Loads a dataset, refusing it when anything is wrong.
pub fn load_dataset(dir: &Path) -> Result<Dataset, DatasetError> {
    let out = check_dataset(dir);
    match (out.dataset, out.problems.is_empty()) {
        (Some(ds), true) => Ok(ds),
        (_, _) => Err(DatasetError::Invalid {
            dir: dir.to_path_buf(),
            problems: out.problems,
        }),
    }
}

/// The mesh file of `identity` in `expression`: `.obj` if present, else `.ply`.
pub fn shape_path(dir: &Path, identity: &str, expression: &str) -> PathBuf {
    let obj = dir.join(identity).join(format!("{expression}.obj"));
    if obj.exists() {
        return obj;
    }
    let ply = dir.join(identity).join(format!("{expression}.ply"));
    if ply.exists() {
        ply
    } else {
        obj
    }
}

/// Reads and validates everything; never stops at the first problem.
pub fn check_dataset(dir: &Path) -> CheckOutcome {
    let mut problems = Vec::new();
    let json_path = dir.join("dataset.json");
    let mut fail = |file: &Path, message: String| {
        problems.push(Problem {
            file: file.to_path_buf(),
            message,
        })
    };
    let text = match std::fs::read_to_string(&json_path) {
        Ok(t) => t,
        Err(e) => {
            fail(&json_path, format!("cannot read: {e}"));
            return CheckOutcome { dataset: None, problems };
        }
    };
    let meta: DatasetJson = match serde_json::from_str(&text) {
        Ok(m) => m,
        Err(e) => {
            fail(&json_path, format!("not a valid dataset description: {e}"));
            return CheckOutcome { dataset: None, problems };
        }
    };
    if meta.format != DATASET_FORMAT {
        fail(&json_path, format!("format is {:?}, expected {DATASET_FORMAT:?}", meta.format));
    }
    let units = Units::parse(&meta.units);
    if units.is_none() {
        fail(&json_path, format!("unknown units {:?} (use \"mm\", \"cm\" or \"m\")", meta.units));
    }
    for (what, names) in [("identity", &meta.identities), ("expression", &meta.expressions)] {
        let mut seen = HashSet::new();
        for n in names.iter() {
            if !seen.insert(n) {
                fail(&json_path, format!("duplicate {what} name {n:?}"));
            }
            if n.is_empty() || n.contains(['/', '\\']) || n == "." || n == ".." {
                fail(&json_path, format!("{what} name {n:?} cannot be a file name"));
            }
        }
        if names.is_empty() {
            fail(&json_path, format!("no {what} listed"));
        }
    }
    let neutral = meta.expressions.iter().position(|e| *e == meta.neutral);
    if neutral.is_none() {
        fail(
            &json_path,
            format!("the neutral expression {:?} is not among the expressions", meta.neutral),
        );
    }
    let scale = units.unwrap_or(Units::Mm).to_mm();

    // Template: the named file, or the first identity's neutral.
    let template_path = match (&meta.template, meta.identities.first()) {
        (Some(t), _) => Some(dir.join(t)),
        (None, Some(id)) => Some(shape_path(dir, id, &meta.neutral)),
        (None, None) => None,
    };
    // Read once: parsed, and (an OBJ template) its text after the vertex lines kept.
    let template = template_path
        .as_ref()
        .and_then(|p| match read_file(p).and_then(|data| Ok((parse_mesh(&data, p)?, data))) {
            Ok((m, data)) => Some((KnownTail::of_template(&data, p, m.n_vertices()), m)),
            Err(e) => {
                fail(p, format!("the template: {}", strip_file_prefix(&e.to_string(), p)));
                None
            }
        });
    let Some((known, mut template)) = template else {
        return CheckOutcome { dataset: None, problems };
    };
    let nv = template.n_vertices();
    template.points.iter_mut().for_each(|p| *p = p.map(|c| c * scale));

    // Every shape, in parallel; problems come back in a deterministic order.
    let (ni, ne) = (meta.identities.len(), meta.expressions.len());
    let f = 3 * nv;
    // Each shape is parsed straight into its place of the one `#I·#E·3#V` buffer: the dataset
    // is held once, never as per-file vectors and then the buffer.
    let task = crate::progress::Task::begin("reading the dataset", ni * ne);
    let mut shapes = vec![0f32; f * ni * ne];
    let failed: Vec<Problem> = shapes
        .par_chunks_mut(f.max(1))
        .enumerate()
        .filter_map(|(c, out)| {
            let path = shape_path(dir, &meta.identities[c / ne], &meta.expressions[c % ne]);
            let read = read_shape(&path, &template, known.as_ref(), scale, out);
            task.inc();
            read.err()
        })
        .collect();
    drop(task);
    problems.extend(failed);

    let mut fail = |file: &Path, message: String| {
        problems.push(Problem {
            file: file.to_path_buf(),
            message,
        })
    };
    let check_ids = |name: &str, ids: &[u32], fail: &mut dyn FnMut(&Path, String)| {
        if let Some(&bad) = ids.iter().find(|&&v| v as usize >= nv) {
            fail(
                &json_path,
                format!("{name} refers to vertex {bad}, but the template has {nv} vertices"),
            );
        }
    };
    let landmarks: BTreeMap<String, u32> = meta.landmarks.clone().unwrap_or_default();
    for (name, &v) in &landmarks {
        if v as usize >= nv {
            fail(
                &json_path,
                format!("landmark {name:?} refers to vertex {v}, but the template has {nv} vertices"),
            );
        }
    }
    if let Some(m) = &meta.markers {
        check_ids("markers", m, &mut fail);
    }
    if let Some(m) = &meta.eval_vertices {
        check_ids("eval_vertices", m, &mut fail);
    }
    let patches = meta.patches.as_ref().and_then(|p| {
        let path = dir.join(p);
        match read_patches(&path, nv) {
            Ok(l) => Some(l),
            Err(msg) => {
                fail(&path, msg);
                None
            }
        }
    });
    let dataset = Dataset {
        root: Some(dir.to_path_buf()),
        units: units.unwrap_or(Units::Mm),
        template,
        identities: meta.identities.clone(),
        expressions: meta.expressions.clone(),
        neutral: neutral.unwrap_or(0),
        shapes,
        landmarks,
        patches,
        markers: meta.markers.clone(),
        eval_vertices: meta.eval_vertices.clone(),
    };
    CheckOutcome {
        dataset: Some(dataset),
        problems,
    }
}

/// The text of an OBJ template after its vertex lines ([`vertex_head_len`]): UVs and faces. A
/// shape file whose text after its own vertex lines is the same, byte for byte, has the
/// template's faces and UVs by construction, so only its vertex lines are parsed. At paper
/// scale the faces were as much of the reading as the coordinates (`docs/performance.md`).
struct KnownTail {
    tail: Vec<u8>,
}

impl KnownTail {
    /// The tail of the template's text `data` when it is an OBJ file (`path`) whose vertex
    /// lines hold all `nv` vertices.
    fn of_template(data: &[u8], path: &Path, nv: usize) -> Option<KnownTail> {
        if MeshFormat::from_path(path) != Some(MeshFormat::Obj) {
            return None;
        }
        let cut = vertex_head_len(data);
        let head = parse_obj_vertices(&data[..cut], path).ok()?;
        (head.len() == nv).then(|| KnownTail {
            tail: data[cut..].to_vec(),
        })
    }

    /// The vertices of the OBJ text `data` when its tail is the template's and its vertex lines
    /// are `nv` valid `v` statements; `None` sends the file to the full reader.
    fn vertices(&self, data: &[u8], path: &Path, nv: usize) -> Option<Vec<[f64; 3]>> {
        let cut = vertex_head_len(data);
        if data[cut..] != self.tail[..] {
            return None;
        }
        // Non-finite coordinates go to the full reader, which names them (`Mesh::validate`).
        parse_obj_vertices(&data[..cut], path)
            .ok()
            .filter(|p| p.len() == nv && p.iter().flatten().all(|c| c.is_finite()))
    }
}

/// Reads one shape into `out` (`3#V`, scaled to mm) and checks it against the template: same
/// vertex count, same faces. With `known` (an OBJ template) an OBJ shape whose faces and UVs are
/// the template's text has only its vertex lines parsed ([`KnownTail`]).
fn read_shape(path: &Path, template: &Mesh, known: Option<&KnownTail>, scale: f64, out: &mut [f32]) -> Result<(), Problem> {
    let problem = |message: String| Problem {
        file: path.to_path_buf(),
        message,
    };
    if !path.exists() {
        return Err(problem("missing file".into()));
    }
    let strip = |e: MeshError| problem(strip_file_prefix(&e.to_string(), path));
    let mesh = match known {
        Some(k) if MeshFormat::from_path(path) == Some(MeshFormat::Obj) => {
            let data = read_file(path).map_err(strip)?;
            if let Some(points) = k.vertices(&data, path, template.n_vertices()) {
                write_scaled(&points, scale, out);
                return Ok(());
            }
            parse_mesh(&data, path).map_err(strip)?
        }
        _ => read_mesh(path).map_err(strip)?,
    };
    if mesh.n_vertices() != template.n_vertices() {
        return Err(problem(format!(
            "has {} vertices, the template {}",
            mesh.n_vertices(),
            template.n_vertices()
        )));
    }
    if mesh.face_offsets != template.face_offsets || mesh.face_indices != template.face_indices {
        return Err(problem(format!(
            "its faces differ from the template's ({} vs {} faces)",
            mesh.n_faces(),
            template.n_faces()
        )));
    }
    write_scaled(&mesh.points, scale, out);
    Ok(())
}

/// `out` (`3#V`) ← `points` × `scale`, as `f32`.
fn write_scaled(points: &[[f64; 3]], scale: f64, out: &mut [f32]) {
    for (o, p) in out.chunks_exact_mut(3).zip(points) {
        for k in 0..3 {
            o[k] = (p[k] * scale) as f32;
        }
    }
}

/// Mesh errors already start with the file name; avoid saying it twice.
fn strip_file_prefix(msg: &str, path: &Path) -> String {
    let prefix = format!("{}: ", path.display());
    msg.strip_prefix(&prefix).unwrap_or(msg).to_string()
}

/// Reads an artist patch layout file and checks it against `n_vertices`.
pub fn read_patches(path: &Path, n_vertices: usize) -> Result<Vec<u32>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read the patch layout: {e}"))?;
    let p: PatchesJson = serde_json::from_str(&text).map_err(|e| format!("not a valid patch layout: {e}"))?;
    if p.format != PATCHES_FORMAT {
        return Err(format!("format is {:?}, expected {PATCHES_FORMAT:?}", p.format));
    }
    if p.labels.len() != n_vertices {
        return Err(format!("has {} labels, the template {} vertices", p.labels.len(), n_vertices));
    }
    if let Some(&bad) = p.labels.iter().find(|&&l| l as usize >= p.labels.len()) {
        return Err(format!(
            "patch id {bad} is not below the vertex count {n_vertices}; ids must be 0..n with none missing"
        ));
    }
    let n = p.labels.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
    let mut used = vec![false; n];
    p.labels.iter().for_each(|&l| used[l as usize] = true);
    if let Some(missing) = used.iter().position(|u| !u) {
        return Err(format!("patch ids must be 0..{n} with none missing; patch {missing} has no vertex"));
    }
    Ok(p.labels)
}
