"""Checks of what the daemon wrote in tests/watch.rs (copied to $RIGSYNTH_CACHE_TEST_OUT/daemon/):

* /metrics parses as Prometheus text (classic and OpenMetrics parsers of prometheus-client) and
  holds the job, stage and queue families;
* the journal, the job sidecar, the error reports and the TOML config validate against their
  schemas in schemas/.
"""

import json
import os
import tomllib
from pathlib import Path

import jsonschema
import pytest
from prometheus_client.openmetrics.parser import text_string_to_metric_families as openmetrics_families
from prometheus_client.parser import text_string_to_metric_families as prometheus_families

ROOT = Path(__file__).resolve().parents[2]
OUT = os.environ.get("RIGSYNTH_CACHE_TEST_OUT", "")
DAEMON = Path(OUT) / "daemon" / "twenty" if OUT else None

pytestmark = pytest.mark.skipif(
    DAEMON is None or not (DAEMON / "metrics.txt").is_file(),
    reason="no daemon output: run cargo test --release --test watch with RIGSYNTH_CACHE_TEST_OUT set first",
)


def schema(name):
    s = json.loads((ROOT / "schemas" / name).read_text())
    jsonschema.Draft202012Validator.check_schema(s)
    return jsonschema.Draft202012Validator(s)


def test_metrics_parse_as_prometheus_and_openmetrics_text():
    text = (DAEMON / "metrics.txt").read_text()
    classic = {f.name: f for f in prometheus_families(text)}
    om = {f.name: f for f in openmetrics_families(text)}
    for families in (classic, om):
        for name in ["rigsynth_jobs_finished", "rigsynth_jobs", "rigsynth_stage_seconds", "rigsynth_stage_queue_depth", "rigsynth_stage_busy_workers"]:
            assert name in families, f"{name} missing: {sorted(families)}"
    done = [s for s in om["rigsynth_jobs_finished"].samples if s.labels.get("state") == "done" and s.name.endswith("_total")]
    assert done and done[0].value == 16
    stages = {s.labels["stage"] for s in om["rigsynth_stage_seconds"].samples}
    assert stages == {"ingest", "register", "global_fit", "local_expression", "local_identity", "export"}
    assert om["rigsynth_stage_seconds"].type == "histogram"


def test_journal_job_sidecar_error_reports_and_config_match_their_schemas():
    journal = json.loads((DAEMON / "journal.json").read_text())
    errors = list(schema("journal.schema.json").iter_errors(journal))
    assert not errors, errors
    job = json.loads((DAEMON / "scan03.job.json").read_text())
    assert not list(schema("job.schema.json").iter_errors(job))
    assert not schema("job.schema.json").is_valid({"format": "rigsynth.job/1", "colour": "red"})
    reports = sorted(DAEMON.glob("*.error.json"))
    assert len(reports) == 4
    for r in reports:
        e = list(schema("error-report.schema.json").iter_errors(json.loads(r.read_text())))
        assert not e, (r, e)
    config = tomllib.loads((DAEMON / "watch.toml").read_text())
    e = list(schema("watch-config.schema.json").iter_errors(config))
    assert not e, e
    assert not schema("watch-config.schema.json").is_valid({"pol_ms": 3})


def test_jobs_endpoint_lists_every_job():
    jobs = json.loads((DAEMON / "jobs.json").read_text())
    states = sorted(j["state"] for j in jobs["jobs"])
    assert states.count("done") == 16 and states.count("failed") == 4
    assert all(j["scan"] and j["claimed"].endswith("Z") for j in jobs["jobs"])
