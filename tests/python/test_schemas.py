"""The landmarks sidecar and registration report schemas accept what rigsynth writes and refuse
malformed files. The report `rigsynth register` wrote in `cargo test --release --test
registration` is validated when that run had $RIGSYNTH_CACHE_TEST_OUT set (tests/run.sh does),
or the one $RIGSYNTH_REGISTRATION_REPORT names."""

import json
import os
from pathlib import Path

import jsonschema
import pytest

ROOT = Path(__file__).resolve().parents[2]
LANDMARKS = json.loads((ROOT / "schemas" / "landmarks.schema.json").read_text(encoding="utf-8"))
REPORT = json.loads((ROOT / "schemas" / "registration-report.schema.json").read_text(encoding="utf-8"))

GOOD = {
    "format": "rigsynth.landmarks/1",
    "units": "mm",
    "points": {"noseTip": [0, -8, 31], "nasion": [0, 36, 12], "chin": [0, -63, 20], "eyeInner_L": [20, 33, 8], "eyeInner_R": [-20, 33, 8]},
}


def test_a_good_sidecar_validates():
    jsonschema.validate(GOOD, LANDMARKS)


@pytest.mark.parametrize(
    "bad",
    [
        {**GOOD, "format": "rigsynth.landmarks/2"},
        {**GOOD, "units": "inch"},
        {**GOOD, "points": {"noseTip": [0, 0, 0]}},
        {**GOOD, "points": {**GOOD["points"], "chin": [0, 1]}},
        {**GOOD, "points": {**GOOD["points"], "chin": [0, "x", 1]}},
        {k: v for k, v in GOOD.items() if k != "units"},
        {**GOOD, "extra": 1},
    ],
)
def test_malformed_sidecars_are_refused(bad):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, LANDMARKS)


def _written_report():
    if os.environ.get("RIGSYNTH_REGISTRATION_REPORT"):
        return Path(os.environ["RIGSYNTH_REGISTRATION_REPORT"])
    out = os.environ.get("RIGSYNTH_CACHE_TEST_OUT", "")
    p = Path(out) / "registration.report.json" if out else None
    return p if p is not None and p.is_file() else None


@pytest.mark.skipif(_written_report() is None, reason="no registration report written (run cargo test --release --test registration with RIGSYNTH_CACHE_TEST_OUT set)")
def test_a_written_report_validates():
    report = json.loads(_written_report().read_text(encoding="utf-8"))
    jsonschema.validate(report, REPORT)
    assert report["method"] == "nicp" and report["accepted"] is True
