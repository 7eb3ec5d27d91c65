//! The rig's UsdSkel stage as Sdf specs for the crate writer: the same stage as the `.usda`
//! (see [`crate::cache::formats::usda`] for its layout), spec for spec and field for field as
//! usd-core itself stores that text layer in a crate file (checked by the pytest that converts
//! one into the other).
//!
//! Each spec's fields are those OpenUSD authors for the text: the pseudo-root's layer metadata
//! and `primChildren`; a prim's `specifier`, `typeName`, `apiSchemas`, `customData`,
//! `primChildren`, `properties`; an attribute's `custom`, `typeName`, `variability`, `default`
//! (or `timeSamples`), `elementSize`, `interpolation`; a relationship's `variability` (uniform)
//! and `targetPaths`.

use std::io::{self, Seek, Write};

use super::crate_writer::{CrateWriter, SpecType, Specifier, Value, Variability};
use crate::cache::data::CacheData;
use crate::cache::formats::usda::{shape_vertices, UsdLayout};
use crate::cache::CACHE_FORMAT;

const IDENTITY: [f64; 16] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];

fn tok(s: &str) -> Value {
    Value::Token(s.to_string())
}

fn tokens<S: AsRef<str>>(items: &[S]) -> Vec<String> {
    items.iter().map(|s| s.as_ref().to_string()).collect()
}

/// An attribute's fields: `custom = false`, its type name, variability and value (`default`,
/// or `timeSamples` for a [`Value::TimeSamples`]), then `extra` (e.g. `interpolation`).
fn attribute(
    cw: &mut CrateWriter<impl Write + Seek>,
    path: &str,
    type_name: &str,
    variability: Variability,
    value: Value,
    extra: &[(&str, Value)],
) -> io::Result<()> {
    let key = if matches!(value, Value::TimeSamples(_)) {
        "timeSamples"
    } else {
        "default"
    };
    let mut fields = vec![
        ("custom", Value::Bool(false)),
        ("typeName", tok(type_name)),
        ("variability", Value::Variability(variability)),
        (key, value),
    ];
    fields.extend(extra.iter().cloned());
    cw.spec(path, SpecType::Attribute, &fields)
}

fn relationship(cw: &mut CrateWriter<impl Write + Seek>, path: &str, targets: Vec<String>) -> io::Result<()> {
    cw.spec(
        path,
        SpecType::Relationship,
        &[
            ("variability", Value::Variability(Variability::Uniform)),
            ("targetPaths", Value::PathsExplicit(targets)),
        ],
    )
}

/// Writes the rig's stage (`name` names the SkelRoot) into `cw` and returns its layout.
pub fn write_stage<W: Write + Seek>(cw: &mut CrateWriter<W>, data: &CacheData<'_>, name: &str) -> io::Result<UsdLayout> {
    let mesh = data.mesh();
    let ns = data.n_shapes();
    let plan = UsdLayout::plan(data, name);
    let (root_path, skel_path, anim_path, mesh_path) = (&plan.root, &plan.skeleton, &plan.animation, &plan.mesh);
    let (shapes, mpu) = (&plan.blend_shapes, plan.meters_per_unit);
    let root = &root_path[1..];
    let uniform = Variability::Uniform;
    let varying = Variability::Varying;

    let layer_data = Value::Dictionary(vec![
        ("generator".into(), Value::String(format!("rigsynth {}", env!("CARGO_PKG_VERSION")))),
        ("rigsynthFormat".into(), Value::String(CACHE_FORMAT.into())),
        ("rigsynthName".into(), Value::String(name.into())),
        ("rigsynthUnits".into(), Value::String(data.units.as_str().into())),
    ]);
    cw.spec(
        "/",
        SpecType::PseudoRoot,
        &[
            ("customLayerData", layer_data),
            ("defaultPrim", tok(root)),
            (
                "documentation",
                Value::String("Blendshape rig: one BlendShape per expression; time code k shows shape k.".into()),
            ),
            ("endTimeCode", Value::Double(ns.saturating_sub(1) as f64)),
            ("framesPerSecond", Value::Double(24.0)),
            ("metersPerUnit", Value::Double(mpu)),
            ("startTimeCode", Value::Double(0.0)),
            ("timeCodesPerSecond", Value::Double(24.0)),
            ("upAxis", tok("Y")),
            ("primChildren", Value::TokenVector(vec![root.to_string()])),
        ],
    )?;
    cw.spec(
        root_path,
        SpecType::Prim,
        &[
            ("specifier", Value::Specifier(Specifier::Def)),
            ("typeName", tok("SkelRoot")),
            ("primChildren", Value::TokenVector(tokens(&["Skel", "Anim", "Face"]))),
        ],
    )?;

    // Skeleton: one joint at the origin.
    cw.spec(
        skel_path,
        SpecType::Prim,
        &[
            ("specifier", Value::Specifier(Specifier::Def)),
            ("typeName", tok("Skeleton")),
            ("apiSchemas", Value::TokenPrepend(vec!["SkelBindingAPI".into()])),
            (
                "properties",
                Value::TokenVector(tokens(&["bindTransforms", "joints", "restTransforms", "skel:animationSource"])),
            ),
        ],
    )?;
    let skel = |p: &str| format!("{skel_path}.{p}");
    attribute(
        cw,
        &skel("bindTransforms"),
        "matrix4d[]",
        uniform,
        Value::Matrix4dArray(vec![IDENTITY]),
        &[],
    )?;
    attribute(cw, &skel("joints"), "token[]", uniform, Value::TokenArray(vec!["root".into()]), &[])?;
    attribute(
        cw,
        &skel("restTransforms"),
        "matrix4d[]",
        uniform,
        Value::Matrix4dArray(vec![IDENTITY]),
        &[],
    )?;
    relationship(cw, &skel("skel:animationSource"), vec![anim_path.clone()])?;

    // Animation: frame k fires shape k.
    cw.spec(
        anim_path,
        SpecType::Prim,
        &[
            ("specifier", Value::Specifier(Specifier::Def)),
            ("typeName", tok("SkelAnimation")),
            ("properties", Value::TokenVector(tokens(&["blendShapes", "blendShapeWeights"]))),
        ],
    )?;
    attribute(
        cw,
        &format!("{anim_path}.blendShapes"),
        "token[]",
        uniform,
        Value::TokenArray(shapes.clone()),
        &[],
    )?;
    let samples = (0..ns)
        .map(|k| {
            let w = (0..ns).map(|j| if j == k { 1.0 } else { 0.0 }).collect();
            (k as f64, Value::FloatArray(w))
        })
        .collect();
    attribute(
        cw,
        &format!("{anim_path}.blendShapeWeights"),
        "float[]",
        varying,
        Value::TimeSamples(samples),
        &[],
    )?;

    // Mesh.
    let mut props: Vec<&str> = vec!["extent", "faceVertexCounts", "faceVertexIndices", "normals", "points"];
    if mesh.uvs.is_some() {
        props.extend(["primvars:st", "primvars:st:indices"]);
    }
    props.extend([
        "primvars:skel:geomBindTransform",
        "primvars:skel:jointIndices",
        "primvars:skel:jointWeights",
        "skel:blendShapes",
        "skel:blendShapeTargets",
        "skel:skeleton",
        "subdivisionScheme",
    ]);
    cw.spec(
        mesh_path,
        SpecType::Prim,
        &[
            ("specifier", Value::Specifier(Specifier::Def)),
            ("typeName", tok("Mesh")),
            ("apiSchemas", Value::TokenPrepend(vec!["SkelBindingAPI".into()])),
            ("primChildren", Value::TokenVector(shapes.clone())),
            ("properties", Value::TokenVector(tokens(&props))),
        ],
    )?;
    let face = |p: &str| format!("{mesh_path}.{p}");
    let vertex = [("interpolation", tok("vertex"))];
    let (lo, hi) = data.extent();
    let f3 = |p: [f64; 3]| p.map(|c| c as f32);
    attribute(
        cw,
        &face("extent"),
        "float3[]",
        varying,
        Value::Vec3fArray(vec![f3(lo), f3(hi)]),
        &[],
    )?;
    let counts = (0..mesh.n_faces()).map(|f| mesh.face(f).len() as i32).collect();
    attribute(cw, &face("faceVertexCounts"), "int[]", varying, Value::IntArray(counts), &[])?;
    let indices = mesh.face_indices.iter().map(|&i| i as i32).collect();
    attribute(cw, &face("faceVertexIndices"), "int[]", varying, Value::IntArray(indices), &[])?;
    let normals = data.neutral_normals.iter().map(|&n| f3(n)).collect();
    attribute(cw, &face("normals"), "normal3f[]", varying, Value::Vec3fArray(normals), &vertex)?;
    let points = mesh.points.iter().map(|&p| f3(p)).collect();
    attribute(cw, &face("points"), "point3f[]", varying, Value::Vec3fArray(points), &[])?;
    if let Some(uv) = &mesh.uvs {
        let st = uv.coords.iter().map(|c| [c[0] as f32, c[1] as f32]).collect();
        let face_varying = [("interpolation", tok("faceVarying"))];
        attribute(
            cw,
            &face("primvars:st"),
            "texCoord2f[]",
            varying,
            Value::Vec2fArray(st),
            &face_varying,
        )?;
        let corners = uv.corner_indices.iter().map(|&i| i as i32).collect();
        attribute(cw, &face("primvars:st:indices"), "int[]", varying, Value::IntArray(corners), &[])?;
    }
    attribute(
        cw,
        &face("primvars:skel:geomBindTransform"),
        "matrix4d",
        varying,
        Value::Matrix4d(IDENTITY),
        &[],
    )?;
    let constant = [("elementSize", Value::Int(1)), ("interpolation", tok("constant"))];
    attribute(
        cw,
        &face("primvars:skel:jointIndices"),
        "int[]",
        varying,
        Value::IntArray(vec![0]),
        &constant,
    )?;
    attribute(
        cw,
        &face("primvars:skel:jointWeights"),
        "float[]",
        varying,
        Value::FloatArray(vec![1.0]),
        &constant,
    )?;
    attribute(
        cw,
        &face("skel:blendShapes"),
        "token[]",
        uniform,
        Value::TokenArray(shapes.clone()),
        &[],
    )?;
    let targets = shapes.iter().map(|s| format!("{mesh_path}/{s}")).collect();
    relationship(cw, &face("skel:blendShapeTargets"), targets)?;
    relationship(cw, &face("skel:skeleton"), vec![skel_path.clone()])?;
    attribute(cw, &face("subdivisionScheme"), "token", uniform, tok("none"), &[])?;

    let mut sparse_shapes = 0;
    for (s, shape_name) in shapes.iter().enumerate() {
        let (sparse, vertices) = shape_vertices(data, s);
        sparse_shapes += usize::from(sparse);
        let shape_path = format!("{mesh_path}/{shape_name}");
        let mut shape_props = vec!["normalOffsets", "offsets"];
        if sparse {
            shape_props.push("pointIndices");
        }
        cw.spec(
            &shape_path,
            SpecType::Prim,
            &[
                ("specifier", Value::Specifier(Specifier::Def)),
                ("typeName", tok("BlendShape")),
                (
                    "customData",
                    Value::Dictionary(vec![("rigsynthName".into(), Value::String(data.names[s].clone()))]),
                ),
                ("properties", Value::TokenVector(tokens(&shape_props))),
            ],
        )?;
        let prop = |p: &str| format!("{shape_path}.{p}");
        let dn = vertices.iter().map(|&v| data.normal_delta_f32(s, v)).collect();
        attribute(cw, &prop("normalOffsets"), "vector3f[]", uniform, Value::Vec3fArray(dn), &[])?;
        let dp = vertices.iter().map(|&v| data.delta_f32(s, v)).collect();
        attribute(cw, &prop("offsets"), "vector3f[]", uniform, Value::Vec3fArray(dp), &[])?;
        if sparse {
            let ids = vertices.iter().map(|&v| v as i32).collect();
            attribute(cw, &prop("pointIndices"), "int[]", uniform, Value::IntArray(ids), &[])?;
        }
    }

    Ok(UsdLayout { sparse_shapes, ..plan })
}
