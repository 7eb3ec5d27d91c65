"""Validates rigsynth blendshape caches with the real clients.

The caches are the ones `cargo test --release --test cache_writer` leaves in the folder named by
$RIGSYNTH_CACHE_TEST_OUT (one sub-folder per cache, each with a manifest.json):

    bash tests/tools/setup.sh
    export RIGSYNTH_CACHE_TEST_OUT=$(mktemp -d)
    cargo test --release --test cache_writer
    .venv/bin/python -m pytest tests/python

- every manifest.json: its hashes and sizes, and schemas/cache-manifest.schema.json;
- every .usda, .usdc and .usdz: opened with usd-core (pxr), every registered UsdValidation validator must report
  0 problems; our structural checks (defaultPrim a SkelRoot, metersPerUnit / upAxis, one
  BlendShape target per name, offsets vs pointIndices counts, the SkelAnimation's one-hot
  frames); UsdSkel evaluation (BlendShapeQuery, and the whole UsdSkel.Cache path from the
  animation through the skinning) must give shape k at weight 1 on shape k, compared with the
  cache's shapes/*.obj;
- every .usdc and .usdz: the layer usd-core reads from it exports to the same text as the
  cache's .usda does (the binary stage equals the text one, spec for spec); the .usdz is the
  package the USDZ specification defines (stored entries, 64-byte aligned, the usdc first); a
  truncated .usdc is refused by usd-core;
- every .glb / .gltf: the Khronos glTF validator (tests/tools/validate_gltf.mjs) must report 0
  errors and 0 warnings. It does not check that there is one target name per morph target, so
  that is checked here (and, with every delta, in the Rust test);
- corrupt caches must fail: a truncated .glb for the validator, a .usda with a missing target
  or a broken binding for our checks and the validators.
"""

import hashlib
import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import jsonschema
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt

ROOT = Path(__file__).resolve().parents[2]
VALIDATE_GLTF = ROOT / "tests" / "tools" / "validate_gltf.mjs"
MANIFEST_SCHEMA = ROOT / "schemas" / "cache-manifest.schema.json"
OUT = os.environ.get("RIGSYNTH_CACHE_TEST_OUT", "")
OUT_DIR = Path(OUT) if OUT else None

needs_out = pytest.mark.skipif(
    OUT_DIR is None, reason="RIGSYNTH_CACHE_TEST_OUT is not set (run cargo test --release --test cache_writer with it first)"
)


def _caches():
    if OUT_DIR is None or not OUT_DIR.is_dir():
        return []
    return sorted(p.parent for p in OUT_DIR.glob("*/manifest.json"))


CACHES = _caches()
USDA = sorted(f for c in CACHES for f in c.glob("*.usda"))
USDC = sorted(f for c in CACHES for f in c.glob("*.usdc"))
USDZ = sorted(f for c in CACHES for f in c.glob("*.usdz"))
USD = USDA + USDC + USDZ
GLTF = sorted(f for c in CACHES for f in list(c.glob("*.glb")) + list(c.glob("*.gltf")))


def _id(p):
    return f"{p.parent.name}/{p.name}"


# ------------------------------------------------------------------------------------------------
# Helpers


def manifest_of(path):
    return json.loads((path.parent / "manifest.json").read_text(encoding="utf-8"))


def read_obj_points(path):
    pts = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.startswith("v "):
                _, x, y, z = line.split()[:4]
                pts.append((float(x), float(y), float(z)))
    return pts


def fresh_stage(usda):
    """A stage on a private, anonymous copy of the file's layer: edits never reach the layer that
    Usd.Stage.Open(path) shares process-wide."""
    return Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(usda)))


def validate_stage(stage):
    """Every registered validator, run on the stage: returns the problems as strings."""
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 0, "no USD validators registered"
    ctx = UsdValidation.ValidationContext(validators)
    return [e.GetErrorAsString() for e in ctx.Validate(stage)]


def find_skinned_mesh(stage):
    root = stage.GetDefaultPrim()
    for prim in Usd.PrimRange(root):
        if prim.IsA(UsdGeom.Mesh) and prim.HasAPI(UsdSkel.BindingAPI):
            return prim
    return None


def usd_problems(stage, expected=None):
    """Our structural checks of a cache stage. `expected` is the manifest (names, units)."""
    problems = []
    root = stage.GetDefaultPrim()
    if not root or not root.IsValid():
        return ["no defaultPrim"]
    if not root.IsA(UsdSkel.Root):
        problems.append(f"defaultPrim {root.GetPath()} is a {root.GetTypeName()}, not a SkelRoot")
    if not stage.HasAuthoredMetadata("metersPerUnit"):
        problems.append("metersPerUnit is not authored")
    if UsdGeom.GetStageUpAxis(stage) != UsdGeom.Tokens.y or not stage.HasAuthoredMetadata("upAxis"):
        problems.append(f"upAxis is {UsdGeom.GetStageUpAxis(stage)!r}, not authored 'Y'")
    if expected is not None and abs(UsdGeom.GetStageMetersPerUnit(stage) - expected["meters_per_unit"]) > 1e-12:
        problems.append(f"metersPerUnit {UsdGeom.GetStageMetersPerUnit(stage)} != {expected['meters_per_unit']}")

    mesh_prim = find_skinned_mesh(stage)
    if mesh_prim is None:
        return problems + ["no Mesh with SkelBindingAPI under the defaultPrim"]
    mesh = UsdGeom.Mesh(mesh_prim)
    n_points = len(mesh.GetPointsAttr().Get() or [])
    counts = mesh.GetFaceVertexCountsAttr().Get() or []
    indices = mesh.GetFaceVertexIndicesAttr().Get() or []
    if sum(counts) != len(indices):
        problems.append("faceVertexCounts do not add up to faceVertexIndices")
    if any(i < 0 or i >= n_points for i in indices):
        problems.append("faceVertexIndices out of range")
    if expected is not None and n_points != expected["vertices"]:
        problems.append(f"{n_points} points, the manifest says {expected['vertices']}")
    normals = mesh.GetNormalsAttr().Get()
    if normals is None or len(normals) != n_points or mesh.GetNormalsInterpolation() != UsdGeom.Tokens.vertex:
        problems.append("normals missing or not per vertex")
    st = UsdGeom.PrimvarsAPI(mesh_prim).GetPrimvar("st")
    if expected is not None and expected["has_uvs"]:
        if not st or st.GetInterpolation() != UsdGeom.Tokens.faceVarying or not st.IsIndexed():
            problems.append("primvars:st missing, not faceVarying or not indexed")
        elif len(st.GetIndices()) != len(indices):
            problems.append("primvars:st:indices count differs from the face corner count")

    binding = UsdSkel.BindingAPI(mesh_prim)
    names = list(binding.GetBlendShapesAttr().Get() or [])
    targets = binding.GetBlendShapeTargetsRel().GetTargets()
    if len(names) != len(targets):
        problems.append(f"{len(names)} blend shape names but {len(targets)} targets")
    if len(set(names)) != len(names):
        problems.append("blend shape names are not unique")
    if expected is not None and names != [e["usd_name"] for e in expected["expressions"]]:
        problems.append(f"skel:blendShapes {names} differ from the manifest")
    for t, name in zip(targets, names):
        prim = stage.GetPrimAtPath(t)
        if not prim or not prim.IsValid():
            problems.append(f"target {t} of {name!r} does not exist")
            continue
        if not prim.IsA(UsdSkel.BlendShape):
            problems.append(f"target {t} is a {prim.GetTypeName()!r}, not a BlendShape")
            continue
        bs = UsdSkel.BlendShape(prim)
        offsets = bs.GetOffsetsAttr().Get()
        normal_offsets = bs.GetNormalOffsetsAttr().Get()
        point_indices = bs.GetPointIndicesAttr().Get() if bs.GetPointIndicesAttr().HasAuthoredValue() else None
        want = len(point_indices) if point_indices is not None else n_points
        if offsets is None or len(offsets) != want:
            problems.append(f"{t}: {0 if offsets is None else len(offsets)} offsets, expected {want}")
        if normal_offsets is None or len(normal_offsets) != want:
            problems.append(f"{t}: normalOffsets count differs from offsets")
        if point_indices is not None and not bs.ValidatePointIndices(point_indices, n_points)[0]:
            problems.append(f"{t}: invalid pointIndices")
        original = prim.GetCustomDataByKey("rigsynthName")
        if expected is not None:
            by_usd = {e["usd_name"]: e["name"] for e in expected["expressions"]}
            if original != by_usd.get(name):
                problems.append(f"{t}: customData rigsynthName {original!r} != {by_usd.get(name)!r}")

    skel = binding.GetSkeleton()
    if not skel or not skel.GetPrim().IsValid():
        problems.append("skel:skeleton does not name a Skeleton")
        return problems
    joints = skel.GetJointsAttr().Get() or []
    if len(joints) < 1:
        problems.append("the Skeleton has no joint")
    for attr in (skel.GetBindTransformsAttr(), skel.GetRestTransformsAttr()):
        if len(attr.Get() or []) != len(joints):
            problems.append(f"{attr.GetName()} count differs from the joint count")
    anim_prim = UsdSkel.BindingAPI(skel.GetPrim()).GetInheritedAnimationSource()
    if not anim_prim or not anim_prim.IsA(UsdSkel.Animation):
        problems.append("the Skeleton has no skel:animationSource SkelAnimation")
        return problems
    anim = UsdSkel.Animation(anim_prim)
    anim_names = list(anim.GetBlendShapesAttr().Get() or [])
    if anim_names != names:
        problems.append("SkelAnimation blendShapes differ from the mesh's skel:blendShapes")
    n = len(names)
    if stage.GetStartTimeCode() != 0 or stage.GetEndTimeCode() != n - 1:
        problems.append(f"time codes {stage.GetStartTimeCode()}..{stage.GetEndTimeCode()}, expected 0..{n - 1}")
    weights_attr = anim.GetBlendShapeWeightsAttr()
    if list(weights_attr.GetTimeSamples()) != [float(k) for k in range(n)]:
        problems.append("blendShapeWeights are not sampled at 0 .. n-1")
    for k in range(n):
        w = list(weights_attr.Get(Usd.TimeCode(k)) or [])
        if w != [1.0 if j == k else 0.0 for j in range(n)]:
            problems.append(f"frame {k} does not fire shape {k} alone")
            break
    return problems


# ------------------------------------------------------------------------------------------------
# Presence


@needs_out
def test_caches_present():
    assert CACHES, f"no caches (*/manifest.json) in {OUT_DIR}: run the Rust test cache_writer with RIGSYNTH_CACHE_TEST_OUT first"
    assert USDA and GLTF, "the caches hold no .usda or no .glb"


@needs_out
@pytest.mark.parametrize("cache", CACHES, ids=lambda p: p.name)
def test_manifest_hashes(cache):
    m = json.loads((cache / "manifest.json").read_text(encoding="utf-8"))
    assert m["format"] == "rigsynth.cache/1"
    for out in m["outputs"]:
        data = (cache / out["path"]).read_bytes()
        assert len(data) == out["bytes"], out["path"]
        assert hashlib.sha256(data).hexdigest() == out["sha256"], out["path"]


@needs_out
@pytest.mark.parametrize("cache", CACHES, ids=lambda p: p.name)
def test_manifest_matches_schema(cache):
    schema = json.loads(MANIFEST_SCHEMA.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    m = json.loads((cache / "manifest.json").read_text(encoding="utf-8"))
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(m), key=str)
    for e in errors:
        print(f"{list(e.absolute_path)}: {e.message}")
    assert errors == []
    # The schema can fail: a manifest with a wrong format tag or a bad hash is refused.
    bad = dict(m, format="rigsynth.cache/0")
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)
    bad = dict(m, outputs=[dict(m["outputs"][0], sha256="xyz")])
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)


# ------------------------------------------------------------------------------------------------
# USD


@needs_out
@pytest.mark.parametrize("usda", USD, ids=_id)
def test_usd_validators_report_nothing(usda):
    stage = Usd.Stage.Open(str(usda))
    assert stage, f"usd-core cannot open {usda}"
    problems = validate_stage(stage)
    for p in problems:
        print(p)
    assert problems == [], f"{len(problems)} USD validation problems in {usda}"


@needs_out
@pytest.mark.parametrize("usda", USD, ids=_id)
def test_usd_structure(usda):
    stage = Usd.Stage.Open(str(usda))
    problems = usd_problems(stage, manifest_of(usda))
    for p in problems:
        print(p)
    assert problems == []


@needs_out
@pytest.mark.parametrize("usda", USD, ids=_id)
def test_usd_blendshapes_evaluate_to_the_shapes(usda):
    m = manifest_of(usda)
    objs = [e.get("obj") for e in m["expressions"]]
    if not all(objs):
        pytest.skip(f"{usda.parent.name} has no shapes/*.obj to compare with")
    stage = Usd.Stage.Open(str(usda))
    mesh_prim = find_skinned_mesh(stage)
    binding = UsdSkel.BindingAPI(mesh_prim)
    points = UsdGeom.Mesh(mesh_prim).GetPointsAttr().Get()
    n = len(m["expressions"])
    scale = max(max(abs(c) for c in p) for p in points)
    tol = 4e-6 * scale + 1e-6  # f32 points and offsets in the stage; OBJs are f64

    query = UsdSkel.BlendShapeQuery(binding)
    assert query.GetNumBlendShapes() == n
    point_indices = query.ComputeBlendShapePointIndices()
    sub_offsets = query.ComputeSubShapePointOffsets()

    # The full UsdSkel path: animation weights at time k, remapped to the mesh's order,
    # blend shapes, then skinning by the (identity) skeleton.
    cache = UsdSkel.Cache()
    assert cache.Populate(UsdSkel.Root(stage.GetDefaultPrim()), Usd.TraverseInstanceProxies())
    skinning = cache.GetSkinningQuery(mesh_prim)
    assert skinning and skinning.HasBlendShapes()
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    anim_query = skel_query.GetAnimQuery()
    mapper = skinning.GetBlendShapeMapper()

    for k, obj in enumerate(objs):
        want = read_obj_points(usda.parent / obj)
        assert len(want) == len(points)
        # (1) BlendShapeQuery with weight 1 on shape k.
        w = Vt.FloatArray([1.0 if j == k else 0.0 for j in range(n)])
        sub_w, bs_idx, sub_idx = query.ComputeSubShapeWeights(w)
        got = Vt.Vec3fArray(points)
        assert query.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, point_indices, sub_offsets, got)
        worst = max(max(abs(g[c] - q[c]) for c in range(3)) for g, q in zip(got, want))
        assert worst <= tol, f"shape {k} ({m['expressions'][k]['name']}): max error {worst} > {tol}"
        # (2) The animation at frame k, through the mapper and the skinning.
        anim_w = anim_query.ComputeBlendShapeWeights(Usd.TimeCode(k))
        mesh_w = mapper.Remap(anim_w) if mapper and not mapper.IsIdentity() else anim_w
        sub_w, bs_idx, sub_idx = query.ComputeSubShapeWeights(Vt.FloatArray(list(mesh_w)))
        posed = Vt.Vec3fArray(points)
        assert query.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, point_indices, sub_offsets, posed)
        xforms = skel_query.ComputeSkinningTransforms(Usd.TimeCode(k))
        assert skinning.ComputeSkinnedPoints(xforms, posed, Usd.TimeCode(k))
        worst = max(max(abs(g[c] - q[c]) for c in range(3)) for g, q in zip(posed, want))
        assert worst <= tol, f"frame {k}: skinned shape max error {worst} > {tol}"


@needs_out
@pytest.mark.parametrize("usd", USDC + USDZ, ids=_id)
def test_binary_usd_equals_the_usda(usd):
    usda = usd.with_suffix(".usda")
    if not usda.exists():
        pytest.skip(f"{usd.parent.name} has no .usda beside {usd.name}")
    ours = Sdf.Layer.FindOrOpen(str(usd))
    assert ours, f"usd-core cannot open {usd}"
    assert ours.GetFileFormat().formatId == ("usdz" if usd.suffix == ".usdz" else "usdc")
    text = Sdf.Layer.OpenAsAnonymous(str(usda)).ExportToString()
    assert ours.ExportToString() == text, f"{usd.name} does not read back as {usda.name}"


@needs_out
@pytest.mark.parametrize("usdz", USDZ, ids=_id)
def test_usdz_is_a_stored_aligned_package(usdz):
    import zipfile

    raw = usdz.read_bytes()
    with zipfile.ZipFile(usdz) as z:
        infos = z.infolist()
        assert infos and infos[0].filename == usdz.with_suffix(".usdc").name
        for info in infos:
            assert info.compress_type == zipfile.ZIP_STORED, info.filename
            assert info.flag_bits & 1 == 0, f"{info.filename} is encrypted"
            # The data starts after the local header (30 bytes), the name and the extra field.
            h = info.header_offset
            assert raw[h : h + 4] == b"PK\x03\x04"
            name_len, extra_len = struct.unpack_from("<HH", raw, h + 26)
            start = h + 30 + name_len + extra_len
            assert start % 64 == 0, f"{info.filename} data at {start}, not 64-byte aligned"
            assert raw[start : start + info.file_size] == z.read(info.filename)
        usdc = usdz.with_suffix(".usdc")
        if usdc.exists():
            assert z.read(infos[0].filename) == usdc.read_bytes()


@needs_out
def test_truncated_usdc_is_refused(tmp_path):
    if not USDC:
        pytest.skip("no .usdc in the caches")
    raw = USDC[0].read_bytes()
    for cut in (len(raw) // 2, len(raw) - 100):
        bad = tmp_path / f"cut{cut}.usdc"
        bad.write_bytes(raw[:cut])
        try:
            layer = Sdf.Layer.FindOrOpen(str(bad))
        except Exception:
            layer = None
        assert not layer, f"usd-core opened a .usdc cut at {cut} of {len(raw)} bytes"


# ------------------------------------------------------------------------------------------------
# glTF


def run_gltf_validator(path):
    node = shutil.which("node")
    assert node, "node not found"
    proc = subprocess.run([node, str(VALIDATE_GLTF), str(path)], capture_output=True, text=True, timeout=600)
    lines = [json.loads(l) for l in proc.stdout.splitlines() if l.strip()]
    assert len(lines) == 1, f"validator output: {proc.stdout!r} {proc.stderr!r}"
    return proc.returncode, lines[0]


def glb_json(path):
    data = path.read_bytes()
    if data[:4] != b"glTF":
        return json.loads(data)
    (length,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20 : 20 + length])


@needs_out
@pytest.mark.parametrize("gltf", GLTF, ids=_id)
def test_khronos_gltf_validator_reports_no_errors_or_warnings(gltf):
    code, report = run_gltf_validator(gltf)
    if report.get("numErrors") or report.get("numWarnings") or code != 0:
        print(json.dumps(report.get("messages", report), indent=1))
    assert report.get("numErrors") == 0 and report.get("numWarnings") == 0 and code == 0
    m = manifest_of(gltf)
    # The validator does not check target names: one per target, in order, unchanged.
    doc = glb_json(gltf)
    mesh = doc["meshes"][0]
    targets = mesh["primitives"][0]["targets"]
    names = [e["name"] for e in m["expressions"]]
    assert mesh["extras"]["targetNames"] == names
    assert mesh["primitives"][0]["extras"]["targetNames"] == names
    assert len(targets) == len(names) == len(mesh["weights"])


# ------------------------------------------------------------------------------------------------
# Corrupt caches must fail.


@needs_out
def test_truncated_glb_is_reported_invalid(tmp_path):
    glbs = [g for g in GLTF if g.suffix == ".glb"]
    assert glbs
    data = glbs[0].read_bytes()
    for cut in (len(data) // 2, len(data) - 8, 40):
        bad = tmp_path / f"cut{cut}.glb"
        bad.write_bytes(data[:cut])
        code, report = run_gltf_validator(bad)
        assert code != 0 and report.get("numErrors", 0) > 0, f"a GLB cut at {cut} bytes passed: {report}"


@needs_out
def test_usda_with_a_missing_target_fails_our_checks(tmp_path):
    usda = USDA[0]
    m = manifest_of(usda)
    stage = fresh_stage(usda)
    assert usd_problems(stage, m) == []
    mesh_prim = find_skinned_mesh(stage)
    first_target = UsdSkel.BindingAPI(mesh_prim).GetBlendShapeTargetsRel().GetTargets()[0]
    assert stage.RemovePrim(first_target)
    bad = tmp_path / "missing_target.usda"
    stage.GetRootLayer().Export(str(bad))
    problems = usd_problems(Usd.Stage.Open(str(bad)), m)
    assert any("does not exist" in p for p in problems), problems


@needs_out
def test_usda_with_broken_binding_fails(tmp_path):
    usda = USDA[0]
    m = manifest_of(usda)
    # One name too many: names and targets no longer pair up.
    stage = fresh_stage(usda)
    binding = UsdSkel.BindingAPI(find_skinned_mesh(stage))
    names = list(binding.GetBlendShapesAttr().Get()) + ["extra"]
    binding.GetBlendShapesAttr().Set(names)
    assert any("targets" in p for p in usd_problems(stage, m))
    # A target that is not a BlendShape.
    stage = fresh_stage(usda)
    mesh_prim = find_skinned_mesh(stage)
    binding = UsdSkel.BindingAPI(mesh_prim)
    scope = stage.DefinePrim(mesh_prim.GetPath().AppendChild("NotAShape"), "Scope")
    targets = binding.GetBlendShapeTargetsRel().GetTargets()
    targets[0] = scope.GetPath()
    binding.GetBlendShapeTargetsRel().SetTargets(targets)
    assert any("not a BlendShape" in p for p in usd_problems(stage, m))
    # Offsets that do not match pointIndices.
    stage = fresh_stage(usda)
    binding = UsdSkel.BindingAPI(find_skinned_mesh(stage))
    bs = UsdSkel.BlendShape(stage.GetPrimAtPath(binding.GetBlendShapeTargetsRel().GetTargets()[0]))
    bs.GetPointIndicesAttr().Set(Vt.IntArray([0]))
    assert any("offsets" in p for p in usd_problems(stage, m))
    # The validators are live: skel properties without SkelBindingAPI are reported.
    stage = fresh_stage(usda)
    mesh_prim = find_skinned_mesh(stage)
    mesh_prim.RemoveAPI(UsdSkel.BindingAPI)
    bad = tmp_path / "no_binding_api.usda"
    stage.GetRootLayer().Export(str(bad))
    assert validate_stage(Usd.Stage.Open(str(bad))) != []
    # And a stage without metersPerUnit / upAxis.
    text = Path(usda).read_text(encoding="utf-8")
    stripped = tmp_path / "no_metadata.usda"
    stripped.write_text(
        "\n".join(l for l in text.splitlines() if not l.strip().startswith(("metersPerUnit", "upAxis"))), encoding="utf-8"
    )
    bad_stage = Usd.Stage.Open(str(stripped))
    assert any("metersPerUnit" in p for p in usd_problems(bad_stage, m))
    assert validate_stage(bad_stage) != []


# ------------------------------------------------------------------------------------------------
# Blender (where it is installed: Debian's `blender` with python3-numpy, 3.4.1 on bookworm; skipped
# elsewhere: tests/run.sh does not install it, ~70 s of apt)

BLENDER = shutil.which("blender")
BLENDER_IMPORT = """
import bpy, json, sys
import numpy
if not hasattr(numpy, "bool"):
    numpy.bool = bool  # Debian bookworm: Blender 3.4.1's glTF importer uses np.bool, gone in numpy 1.24
path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
"""


def blender_report(glb, body, tmp_path):
    """Runs Blender in the background: imports `glb`, then runs `body`, which prints one line
    `RIGSYNTH_RESULT <json>`; returns that JSON."""
    script = tmp_path / "blender_check.py"
    script.write_text(BLENDER_IMPORT + body, encoding="utf-8")
    run = subprocess.run(
        [BLENDER, "--background", "--factory-startup", "--python", str(script), "--", str(glb)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    line = next((l for l in run.stdout.splitlines() if l.startswith("RIGSYNTH_RESULT ")), None)
    assert line is not None, run.stdout[-2000:]
    return json.loads(line.split(" ", 1)[1])


SHAPE_KEYS = """
keys = {}
for ob in bpy.data.objects:
    if ob.type == "MESH" and ob.data.shape_keys:
        keys[ob.name] = [k.name for k in ob.data.shape_keys.key_blocks]
print("RIGSYNTH_RESULT " + json.dumps(keys))
"""


@needs_out
@pytest.mark.skipif(BLENDER is None, reason="blender is not installed (apt-get install blender)")
@pytest.mark.parametrize("glb", [g for g in GLTF if g.suffix == ".glb" and g.parent.name.startswith("conventions-")], ids=_id)
def test_blender_imports_the_shape_keys_by_name(glb, tmp_path):
    """The ICT- and the ARKit-named cache of tests/conventions.rs: Blender's glTF importer makes one
    shape key per morph target, with the cache's names."""
    keys = blender_report(glb, SHAPE_KEYS, tmp_path)
    assert len(keys) == 1, keys
    (names,) = keys.values()
    want = [e["name"] for e in manifest_of(glb)["expressions"]]
    # Blender adds the basis key first; then one key per morph target, named as in the cache.
    assert names[1:] == want, (names, want)
