//! The `usda` cache format: the rig as a USD text stage `<name>.usda` with UsdSkel blend
//! shapes.
//!
//! Stage layout (`<Root>` is the cache name made a USD identifier):
//!
//! ```text
//! /<Root>                SkelRoot, the defaultPrim
//! /<Root>/Skel           Skeleton, one joint "root" (identity bind/rest transforms),
//!                        SkelBindingAPI with skel:animationSource = </<Root>/Anim>
//! /<Root>/Anim           SkelAnimation: blendShapes + time-sampled blendShapeWeights
//! /<Root>/Face           Mesh (SkelBindingAPI): the template's polygons, points, normals, st
//! /<Root>/Face/<shape>   BlendShape per expression: offsets, normalOffsets, pointIndices
//! ```
//!
//! - **Units and axes**: points stay in the rig's units; `metersPerUnit` says which
//!   (0.001 for mm, 0.01 for cm, 1 for m). `upAxis = "Y"`. Orientation is USD's default
//!   `rightHanded` (counter-clockwise front faces), the same as the rig's polygons.
//! - **Mesh**: `faceVertexCounts` / `faceVertexIndices` keep the polygons as they are (quads
//!   stay quads), `subdivisionScheme = "none"` (normals are authored), `normals` are per vertex
//!   (see [`crate::cache::data`]), `primvars:st` is `faceVarying` and indexed by the per-corner UV
//!   indices (`primvars:st:indices`), in the OBJ convention (origin bottom left), as USD wants.
//!   `extent` bounds the neutral and every shape. The mesh is rigidly bound to the single joint
//!   (`primvars:skel:jointIndices = [0]`, `jointWeights = [1]`, constant) so skinning is the
//!   identity and only the blend shapes move it.
//! - **Blend shapes**: `offsets` are `f32(shape − neutral)` in the rig's units, `normalOffsets`
//!   `f32(n_shape − n_neutral)`. When the vertices with a non-zero offset or normal offset are
//!   few enough that it is smaller, only those are written, with `pointIndices` (an unmoved
//!   shape keeps one zero entry). `skel:blendShapes` (tokens) and `skel:blendShapeTargets`
//!   (relationships to the BlendShape prims) are parallel, in model order.
//! - **Names**: blend shape names must be USD identifiers: [`usd_identifiers`] replaces other
//!   characters by `_`, prefixes a leading digit with `_` and makes duplicates unique with `_2`,
//!   `_3`, …; the original name is kept in each BlendShape's `customData.rigsynthName`.
//! - **Animation**: time code `k` (0-based) has weight 1 on shape `k` and 0 elsewhere;
//!   `startTimeCode = 0`, `endTimeCode = #S − 1`, 24 time codes per second, so scrubbing the
//!   timeline plays every shape in turn.

use std::collections::HashSet;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::{BoxError, CacheWriter, FormatReport, ManifestSection, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::manifest::Manifest;
use crate::cache::{CacheRequest, CACHE_FORMAT};

/// Why a USD file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum UsdError {
    /// Writing the `.usda` stage (atomically, streamed through a temporary file) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// Path of the `.usda` file being written.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
}

/// What was written, for the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UsdLayout {
    /// Path of the SkelRoot (the defaultPrim), e.g. `/anna`.
    pub root: String,
    /// Path of the Mesh.
    pub mesh: String,
    /// Path of the Skeleton.
    pub skeleton: String,
    /// Path of the SkelAnimation.
    pub animation: String,
    /// Blend shape names (identifiers), parallel to the expressions.
    pub blend_shapes: Vec<String>,
    /// Number of blend shapes written with `pointIndices`.
    pub sparse_shapes: usize,
    /// Metres per stage unit.
    pub meters_per_unit: f64,
}

impl UsdLayout {
    /// The prim paths and blend shape names of the stage of `data` whose SkelRoot `name` names
    /// (`sparse_shapes` is 0: the writer counts them).
    pub(crate) fn plan(data: &CacheData<'_>, name: &str) -> UsdLayout {
        let root = usd_identifier(name);
        UsdLayout {
            root: format!("/{root}"),
            mesh: format!("/{root}/Face"),
            skeleton: format!("/{root}/Skel"),
            animation: format!("/{root}/Anim"),
            blend_shapes: usd_identifiers(&data.names),
            sparse_shapes: 0,
            meters_per_unit: data.meters_per_unit(),
        }
    }
}

impl ManifestSection for UsdLayout {
    fn record(self: Box<Self>, manifest: &mut Manifest) {
        manifest.usd = Some(*self);
    }
}

/// The `usda` format: `<name>.usda` (kind `usda`); manifest section `usd`.
pub struct UsdaWriter;

impl CacheWriter for UsdaWriter {
    fn name(&self) -> &'static str {
        "usda"
    }

    fn description(&self) -> &'static str {
        "USD stage <name>.usda, UsdSkel blend shapes (input units)"
    }

    fn in_default_set(&self) -> bool {
        true
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let file = format!("{}.usda", req.name);
        let layout = write_usda(&dir.join(&file), data, &req.name)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "usda")],
            steps: Vec::new(),
            section: Some(Box::new(layout)),
        })
    }
}

/// `name` as a USD identifier: `[A-Za-z_][A-Za-z0-9_]*`, other characters replaced by `_`,
/// a leading digit prefixed with `_`, the empty string → `_`.
pub fn usd_identifier(name: &str) -> String {
    let mut out: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' })
        .collect();
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, '_');
    }
    out
}

/// [`usd_identifier`] of every name, made unique: a name already taken (by an earlier name)
/// gets the first free suffix `_2`, `_3`, …, in order. A name that is an identifier and
/// unique (and not the renaming of an earlier one) is kept as it is.
pub fn usd_identifiers(names: &[String]) -> Vec<String> {
    let base: Vec<String> = names.iter().map(|n| usd_identifier(n)).collect();
    let mut taken: HashSet<String> = HashSet::new();
    let mut out = Vec::with_capacity(names.len());
    for b in &base {
        let mut candidate = b.clone();
        let mut k = 2;
        while taken.contains(&candidate) {
            candidate = format!("{b}_{k}");
            k += 1;
        }
        taken.insert(candidate.clone());
        out.push(candidate);
    }
    out
}

/// A USD string literal (double-quoted, escaped).
pub(crate) fn usd_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\x{:02x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Writes `items` as a USD array, `per_line` items per line.
fn write_array<W: Write, T>(
    w: &mut W,
    items: &[T],
    per_line: usize,
    indent: &str,
    mut item: impl FnMut(&mut W, &T) -> io::Result<()>,
) -> io::Result<()> {
    w.write_all(b"[")?;
    for (i, x) in items.iter().enumerate() {
        if i > 0 {
            if i % per_line == 0 {
                write!(w, ",\n{indent}    ")?;
            } else {
                w.write_all(b", ")?;
            }
        }
        item(w, x)?;
    }
    w.write_all(b"]")
}

fn write_vec3<W: Write>(w: &mut W, v: &[f32; 3]) -> io::Result<()> {
    write!(w, "({:?}, {:?}, {:?})", v[0], v[1], v[2])
}

const IDENTITY: &str = "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1) )";

/// Writes `data` as a `.usda` stage to `path` (atomically); `name` names the SkelRoot.
pub fn write_usda(path: &Path, data: &CacheData<'_>, name: &str) -> Result<UsdLayout, UsdError> {
    let mut layout = None;
    atomic::write_with(path, |w| {
        layout = Some(write_stage(w, data, name)?);
        Ok(())
    })
    .map_err(|source| UsdError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    layout.ok_or_else(|| UsdError::Io {
        file: path.to_path_buf(),
        source: io::Error::other("nothing was written"),
    })
}

/// Whether shape `s` is written sparse, and the vertices it lists (all when dense).
pub(crate) fn shape_vertices(data: &CacheData<'_>, s: usize) -> (bool, Vec<usize>) {
    let nv = data.n_vertices();
    let moved: Vec<usize> = (0..nv)
        .filter(|&v| data.delta_f32(s, v) != [0.0; 3] || data.normal_delta_f32(s, v) != [0.0; 3])
        .collect();
    // Dense: 24 bytes per vertex (offset + normal offset); sparse: 28 per listed vertex.
    if 28 * moved.len().max(1) < 24 * nv {
        (true, if moved.is_empty() { vec![0] } else { moved })
    } else {
        (false, (0..nv).collect())
    }
}

fn write_stage<W: Write>(w: &mut W, data: &CacheData<'_>, name: &str) -> io::Result<UsdLayout> {
    let mesh = data.mesh();
    let ns = data.n_shapes();
    let plan = UsdLayout::plan(data, name);
    let (root_path, skel_path, anim_path, mesh_path) = (&plan.root, &plan.skeleton, &plan.animation, &plan.mesh);
    let (shapes, mpu) = (&plan.blend_shapes, plan.meters_per_unit);
    let root = &root_path[1..];

    writeln!(w, "#usda 1.0")?;
    writeln!(w, "(")?;
    writeln!(w, "    customLayerData = {{")?;
    writeln!(
        w,
        "        string generator = {}",
        usd_string(&format!("rigsynth {}", env!("CARGO_PKG_VERSION")))
    )?;
    writeln!(w, "        string rigsynthFormat = {}", usd_string(CACHE_FORMAT))?;
    writeln!(w, "        string rigsynthName = {}", usd_string(name))?;
    writeln!(w, "        string rigsynthUnits = {}", usd_string(data.units.as_str()))?;
    writeln!(w, "    }}")?;
    writeln!(w, "    defaultPrim = {}", usd_string(root))?;
    writeln!(
        w,
        "    doc = \"Blendshape rig: one BlendShape per expression; time code k shows shape k.\""
    )?;
    writeln!(w, "    endTimeCode = {}", ns.saturating_sub(1))?;
    writeln!(w, "    framesPerSecond = 24")?;
    writeln!(w, "    metersPerUnit = {mpu:?}")?;
    writeln!(w, "    startTimeCode = 0")?;
    writeln!(w, "    timeCodesPerSecond = 24")?;
    writeln!(w, "    upAxis = \"Y\"")?;
    writeln!(w, ")")?;
    writeln!(w)?;

    writeln!(w, "def SkelRoot {}", usd_string(root))?;
    writeln!(w, "{{")?;

    // Skeleton: one joint at the origin.
    writeln!(w, "    def Skeleton \"Skel\" (")?;
    writeln!(w, "        prepend apiSchemas = [\"SkelBindingAPI\"]")?;
    writeln!(w, "    )")?;
    writeln!(w, "    {{")?;
    writeln!(w, "        uniform matrix4d[] bindTransforms = [{IDENTITY}]")?;
    writeln!(w, "        uniform token[] joints = [\"root\"]")?;
    writeln!(w, "        uniform matrix4d[] restTransforms = [{IDENTITY}]")?;
    writeln!(w, "        rel skel:animationSource = <{anim_path}>")?;
    writeln!(w, "    }}")?;
    writeln!(w)?;

    // Animation: frame k fires shape k.
    writeln!(w, "    def SkelAnimation \"Anim\"")?;
    writeln!(w, "    {{")?;
    write!(w, "        uniform token[] blendShapes = ")?;
    write_array(w, shapes, 8, "        ", |w, s| w.write_all(usd_string(s).as_bytes()))?;
    writeln!(w)?;
    writeln!(w, "        float[] blendShapeWeights.timeSamples = {{")?;
    for k in 0..ns {
        write!(w, "            {k}: [")?;
        for j in 0..ns {
            if j > 0 {
                w.write_all(b", ")?;
            }
            w.write_all(if j == k { b"1" } else { b"0" })?;
        }
        writeln!(w, "],")?;
    }
    writeln!(w, "        }}")?;
    writeln!(w, "    }}")?;
    writeln!(w)?;

    // Mesh.
    let (lo, hi) = data.extent();
    let ind = "        ";
    writeln!(w, "    def Mesh \"Face\" (")?;
    writeln!(w, "        prepend apiSchemas = [\"SkelBindingAPI\"]")?;
    writeln!(w, "    )")?;
    writeln!(w, "    {{")?;
    writeln!(w, "{ind}float3[] extent = [{:?}, {:?}]", tuple3(lo), tuple3(hi))?;
    write!(w, "{ind}int[] faceVertexCounts = ")?;
    let counts: Vec<usize> = (0..mesh.n_faces()).map(|f| mesh.face(f).len()).collect();
    write_array(w, &counts, 32, ind, |w, c| write!(w, "{c}"))?;
    writeln!(w)?;
    write!(w, "{ind}int[] faceVertexIndices = ")?;
    write_array(w, &mesh.face_indices, 32, ind, |w, i| write!(w, "{i}"))?;
    writeln!(w)?;
    write!(w, "{ind}normal3f[] normals = ")?;
    let normals: Vec<[f32; 3]> = data.neutral_normals.iter().map(|n| n.map(|c| c as f32)).collect();
    write_array(w, &normals, 4, ind, write_vec3)?;
    writeln!(w, " (\n{ind}    interpolation = \"vertex\"\n{ind})")?;
    write!(w, "{ind}point3f[] points = ")?;
    let points: Vec<[f32; 3]> = mesh.points.iter().map(|p| p.map(|c| c as f32)).collect();
    write_array(w, &points, 4, ind, write_vec3)?;
    writeln!(w)?;
    if let Some(uv) = &mesh.uvs {
        write!(w, "{ind}texCoord2f[] primvars:st = ")?;
        write_array(w, &uv.coords, 6, ind, |w, c| write!(w, "({:?}, {:?})", c[0] as f32, c[1] as f32))?;
        writeln!(w, " (\n{ind}    interpolation = \"faceVarying\"\n{ind})")?;
        write!(w, "{ind}int[] primvars:st:indices = ")?;
        write_array(w, &uv.corner_indices, 32, ind, |w, i| write!(w, "{i}"))?;
        writeln!(w)?;
    }
    writeln!(w, "{ind}matrix4d primvars:skel:geomBindTransform = {IDENTITY}")?;
    writeln!(
        w,
        "{ind}int[] primvars:skel:jointIndices = [0] (\n{ind}    elementSize = 1\n{ind}    interpolation = \"constant\"\n{ind})"
    )?;
    writeln!(
        w,
        "{ind}float[] primvars:skel:jointWeights = [1] (\n{ind}    elementSize = 1\n{ind}    interpolation = \"constant\"\n{ind})"
    )?;
    write!(w, "{ind}uniform token[] skel:blendShapes = ")?;
    write_array(w, shapes, 8, ind, |w, s| w.write_all(usd_string(s).as_bytes()))?;
    writeln!(w)?;
    write!(w, "{ind}rel skel:blendShapeTargets = ")?;
    write_array(w, shapes, 4, ind, |w, s| write!(w, "<{mesh_path}/{s}>"))?;
    writeln!(w)?;
    writeln!(w, "{ind}rel skel:skeleton = <{skel_path}>")?;
    writeln!(w, "{ind}uniform token subdivisionScheme = \"none\"")?;

    let mut sparse_shapes = 0;
    for (s, shape_name) in shapes.iter().enumerate() {
        let (sparse, vertices) = shape_vertices(data, s);
        sparse_shapes += usize::from(sparse);
        let ind2 = "            ";
        writeln!(w)?;
        writeln!(w, "{ind}def BlendShape {} (", usd_string(shape_name))?;
        writeln!(w, "{ind}    customData = {{")?;
        writeln!(w, "{ind}        string rigsynthName = {}", usd_string(&data.names[s]))?;
        writeln!(w, "{ind}    }}")?;
        writeln!(w, "{ind})")?;
        writeln!(w, "{ind}{{")?;
        write!(w, "{ind2}uniform vector3f[] normalOffsets = ")?;
        let dn: Vec<[f32; 3]> = vertices.iter().map(|&v| data.normal_delta_f32(s, v)).collect();
        write_array(w, &dn, 4, ind2, write_vec3)?;
        writeln!(w)?;
        write!(w, "{ind2}uniform vector3f[] offsets = ")?;
        let dp: Vec<[f32; 3]> = vertices.iter().map(|&v| data.delta_f32(s, v)).collect();
        write_array(w, &dp, 4, ind2, write_vec3)?;
        writeln!(w)?;
        if sparse {
            write!(w, "{ind2}uniform int[] pointIndices = ")?;
            write_array(w, &vertices, 32, ind2, |w, i| write!(w, "{i}"))?;
            writeln!(w)?;
        }
        writeln!(w, "{ind}}}")?;
    }
    writeln!(w, "    }}")?;
    writeln!(w, "}}")?;

    Ok(UsdLayout { sparse_shapes, ..plan })
}

/// `p` as an `f32` tuple (for `{:?}` printing as a USD `float3`).
fn tuple3(p: [f64; 3]) -> (f32, f32, f32) {
    (p[0] as f32, p[1] as f32, p[2] as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_are_valid_and_unique() {
        let names: Vec<String> = ["jawOpen", "mouth smile-L", "3d", "", "mouth_smile_L", "mouth_smile_L", "é"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let ids = usd_identifiers(&names);
        assert_eq!(
            ids,
            ["jawOpen", "mouth_smile_L", "_3d", "_", "mouth_smile_L_2", "mouth_smile_L_3", "__2"]
        );
        let set: HashSet<&String> = ids.iter().collect();
        assert_eq!(set.len(), ids.len());
        for id in &ids {
            assert!(id.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_'));
            assert!(id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
        }
    }

    #[test]
    fn strings_are_escaped() {
        assert_eq!(usd_string("a\"b\\c\nd"), "\"a\\\"b\\\\c\\nd\"");
        assert_eq!(usd_string("é"), "\"é\"");
    }
}
