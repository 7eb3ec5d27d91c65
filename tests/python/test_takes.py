"""Validates the takes `cargo test --release --test take` leaves in $RIGSYNTH_CACHE_TEST_OUT/takes
(the caches they drive are in takes-src/caches) with the real clients:

- every take's .usda: usd-core composes it over the cache's USD file, every registered validator
  reports nothing, and UsdSkel evaluation at the first, a middle and the last frame (animation →
  blend shapes → skinning) gives the neutral plus the weighted sum of the shapes' deltas, with the
  weights read from the take's own source file (CSV or JSON) through the report's mapping, and the
  shapes from the cache's OBJs;
- every take's .glb: the Khronos glTF validator reports 0 errors and 0 warnings, and the
  animation's sampler at those frames, applied to the glb's morph targets (sparse accessors
  included), gives the same points (in metres) as the weighted shapes;
- where Blender is installed: its glTF importer makes one curve per driven shape key, keyed with
  the take's weights.
"""

import csv
import json
import os
import shutil
import struct
from pathlib import Path

import pytest
from pxr import Usd, UsdGeom, UsdSkel, Vt

from test_caches import blender_report, find_skinned_mesh, glb_json, read_obj_points, run_gltf_validator, validate_stage

OUT = os.environ.get("RIGSYNTH_CACHE_TEST_OUT", "")
TAKES = sorted(Path(OUT).glob("takes/*/take.json")) if OUT else []
needs_takes = pytest.mark.skipif(not TAKES, reason="no takes in $RIGSYNTH_CACHE_TEST_OUT/takes (run cargo test --release --test take)")


def _id(p):
    return p.parent.name


def source_weights(report):
    """The take's frames as {column: weight} dicts, read from its source file."""
    src = Path(report["source"])
    if src.suffix == ".json":
        t = json.loads(src.read_text(encoding="utf-8"))
        return [dict(zip(t["shapes"], f["weights"])) for f in t["frames"]]
    with open(src, newline="", encoding="utf-8") as f:
        return [{k: float(v) for k, v in row.items() if k in {m["column"] for m in report["mapping"]}} for row in csv.DictReader(f)]


def expected_points(report, cache, frame):
    """neutral + Σ w_s (shape_s − neutral) for one frame, in the cache's units."""
    m = json.loads((cache / "manifest.json").read_text(encoding="utf-8"))
    neutral = read_obj_points(cache / f"{m['name']}.obj")
    shapes = {e["name"]: read_obj_points(cache / e["obj"]) for e in m["expressions"]}
    row = source_weights(report)[frame]
    out = [list(p) for p in neutral]
    for col in report["mapping"]:
        w = row[col["column"]]
        for s in col["shapes"]:
            for v, (p, q) in enumerate(zip(shapes[s], neutral)):
                for c in range(3):
                    out[v][c] += w * (p[c] - q[c])
    return out, m


def frames_to_check(report):
    n = report["frames"]
    return sorted({0, n // 2, n - 1})


def cache_of(report):
    return Path(OUT) / "takes-src" / "caches" / report["cache"]


@needs_takes
@pytest.mark.parametrize("take", TAKES, ids=_id)
def test_usd_take_evaluates_to_the_weighted_shapes(take):
    report = json.loads(take.read_text(encoding="utf-8"))
    usda = take.parent / f"{report['take']}.usda"
    stage = Usd.Stage.Open(str(usda))
    assert stage, f"usd-core cannot open {usda}"
    problems = validate_stage(stage)
    assert problems == [], problems
    assert stage.GetTimeCodesPerSecond() == report["fps"]
    mesh_prim = find_skinned_mesh(stage)
    binding = UsdSkel.BindingAPI(mesh_prim)
    points = UsdGeom.Mesh(mesh_prim).GetPointsAttr().Get()
    query = UsdSkel.BlendShapeQuery(binding)
    point_indices = query.ComputeBlendShapePointIndices()
    sub_offsets = query.ComputeSubShapePointOffsets()
    cache = UsdSkel.Cache()
    assert cache.Populate(UsdSkel.Root(stage.GetDefaultPrim()), Usd.TraverseInstanceProxies())
    skinning = cache.GetSkinningQuery(mesh_prim)
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    anim_query = skel_query.GetAnimQuery()
    mapper = skinning.GetBlendShapeMapper()
    times = anim_query.GetBlendShapeWeightTimeSamples()
    assert len(times) == report["frames"]
    scale = max(max(abs(c) for c in p) for p in points)
    for k in frames_to_check(report):
        want, _ = expected_points(report, cache_of(report), k)
        t = Usd.TimeCode(times[k])
        w = anim_query.ComputeBlendShapeWeights(t)
        w = mapper.Remap(w) if mapper and not mapper.IsIdentity() else w
        sub_w, bs_idx, sub_idx = query.ComputeSubShapeWeights(Vt.FloatArray(list(w)))
        posed = Vt.Vec3fArray(points)
        assert query.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, point_indices, sub_offsets, posed)
        assert skinning.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(t), posed, t)
        worst = max(max(abs(g[c] - q[c]) for c in range(3)) for g, q in zip(posed, want))
        assert worst <= 4e-6 * scale + 1e-6, f"frame {k}: max error {worst}"


def read_accessor(doc, bin_chunk, index):
    """A FLOAT accessor as a list of tuples (sparse substitution applied)."""
    a = doc["accessors"][index]
    assert a["componentType"] == 5126
    n_comp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a["type"]]
    count = a["count"]
    if "bufferView" in a:
        v = doc["bufferViews"][a["bufferView"]]
        stride = v.get("byteStride", 4 * n_comp)
        base = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        out = [struct.unpack_from(f"<{n_comp}f", bin_chunk, base + i * stride) for i in range(count)]
    else:
        out = [(0.0,) * n_comp] * count
    sp = a.get("sparse")
    if sp:
        iv = doc["bufferViews"][sp["indices"]["bufferView"]]
        fmt = {5121: "B", 5123: "H", 5125: "I"}[sp["indices"]["componentType"]]
        ibase = iv.get("byteOffset", 0) + sp["indices"].get("byteOffset", 0)
        idx = struct.unpack_from(f"<{sp['count']}{fmt}", bin_chunk, ibase)
        vv = doc["bufferViews"][sp["values"]["bufferView"]]
        vbase = vv.get("byteOffset", 0) + sp["values"].get("byteOffset", 0)
        out = list(out)
        for j, i in enumerate(idx):
            out[i] = struct.unpack_from(f"<{n_comp}f", bin_chunk, vbase + 4 * n_comp * j)
    return out


def glb_bin(path):
    data = path.read_bytes()
    (json_len,) = struct.unpack_from("<I", data, 12)
    return data[20 + json_len + 8 :]


@needs_takes
@pytest.mark.parametrize("take", TAKES, ids=_id)
def test_gltf_take_samples_to_the_weighted_shapes(take):
    report = json.loads(take.read_text(encoding="utf-8"))
    glb = take.parent / f"{report['take']}.glb"
    code, v = run_gltf_validator(glb)
    assert v.get("numErrors") == 0 and v.get("numWarnings") == 0 and code == 0, v.get("messages")
    doc, b = glb_json(glb), glb_bin(glb)
    prim = doc["meshes"][0]["primitives"][0]
    anim = doc["animations"][0]
    channel = anim["channels"][0]
    assert channel["target"]["path"] == "weights"
    assert doc["nodes"][channel["target"]["node"]]["mesh"] == 0
    sampler = anim["samplers"][channel["sampler"]]
    times = [t[0] for t in read_accessor(doc, b, sampler["input"])]
    weights = [w[0] for w in read_accessor(doc, b, sampler["output"])]
    nt = len(prim["targets"])
    assert len(times) == report["frames"] and len(weights) == nt * len(times)
    base = read_accessor(doc, b, prim["attributes"]["POSITION"])
    deltas = [read_accessor(doc, b, t["POSITION"]) for t in prim["targets"]]
    source = [s[0] for s in read_accessor_uint(doc, b, prim["extras"]["sourceVertexAccessor"])]
    scale = max(max(abs(c) for c in p) for p in base)  # metres
    tol = 4e-6 * scale + 1e-9  # f32 positions and deltas
    for k in frames_to_check(report):
        want, m = expected_points(report, cache_of(report), k)
        mpu = m["meters_per_unit"]
        w = weights[k * nt : (k + 1) * nt]  # the sampler's value at key k
        for i, p in enumerate(base):
            got = [p[c] + sum(w[j] * deltas[j][i][c] for j in range(nt)) for c in range(3)]
            q = want[source[i]]
            err = max(abs(got[c] - q[c] * mpu) for c in range(3))
            assert err <= tol, f"frame {k}, glTF vertex {i}: {err} m > {tol} m"


def read_accessor_uint(doc, bin_chunk, index):
    a = doc["accessors"][index]
    assert a["componentType"] == 5125 and a["type"] == "SCALAR"
    v = doc["bufferViews"][a["bufferView"]]
    base = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    return [struct.unpack_from("<I", bin_chunk, base + 4 * i) for i in range(a["count"])]


TAKE_CURVES = """
curves = {}
for key in bpy.data.shape_keys:
    action = key.animation_data and key.animation_data.action
    for fc in (action.fcurves if action else []):
        if fc.data_path.startswith('key_blocks["') and fc.data_path.endswith('"].value'):
            name = fc.data_path[len('key_blocks["') : -len('"].value')]
            curves[name] = [p.co[1] for p in fc.keyframe_points]
print("RIGSYNTH_RESULT " + json.dumps(curves))
"""


@needs_takes
@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed (apt-get install blender)")
@pytest.mark.parametrize("take", TAKES, ids=_id)
def test_blender_imports_the_take_as_shape_key_curves(take, tmp_path):
    """Blender's glTF importer turns the take's animation into one curve per shape key whose keys
    are the take's weights."""
    report = json.loads(take.read_text(encoding="utf-8"))
    curves = blender_report(take.parent / f"{report['take']}.glb", TAKE_CURVES, tmp_path)
    rows = source_weights(report)
    for col in report["mapping"]:
        for shape in col["shapes"]:
            assert shape in curves, (shape, sorted(curves))
            keys = curves[shape]
            assert len(keys) == report["frames"], (shape, len(keys))
            for k in frames_to_check(report):
                assert abs(keys[k] - rows[k][col["column"]]) < 1e-6, (shape, k, keys[k])
