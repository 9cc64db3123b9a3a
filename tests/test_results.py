"""Aggregation: curves gathered from verified runs, and a refusal for any run that no longer checks out."""

import json

import numpy as np
import pytest

from imgep.campaign import load_spec
from imgep.executors import run_campaign
from imgep.formats.manifest import MANIFEST_FILE, ManifestError
from imgep.formats.run import load_run
from imgep.results import (
    ResultsError,
    aggregate,
    curves,
    final_coverage,
    load_results,
    run_arrays,
    run_sources,
    write_results,
)

SPEC = 'name = "r"\nepisodes = 400\nseeds = 3\nalgorithms = ["rpe", "rge-efr"]\n'


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    (root / "r.toml").write_text(SPEC)
    run_campaign(load_spec(root / "r.toml"), root, log=lambda line: None)
    return root


def test_aggregate_gathers_every_run_in_order(campaign, tmp_path):
    results = aggregate(campaign / MANIFEST_FILE)
    assert results["variants"] == ["dmp"] and results["algorithms"] == ["rpe", "rge-efr"]
    assert results["campaign"] == "r" and results["grid"] == 30
    entry = results["groups"]["dmp"]["rge-efr"]
    assert entry["seeds"] == [0, 1, 2] and entry["settings"]["bootstrap"] == 100
    record, arrays = load_run(campaign / entry["runs"][1])
    assert entry["coverage"][1] == record["coverage"]["ratio"] and entry["final"][1] == record["coverage"]["ratio"][-1]
    c = curves(results, "dmp")
    assert c["rpe"]["coverage"].shape == (3, len(results["episodes"])) and c["rpe"]["episodes"][-1] == 400
    np.testing.assert_array_equal(final_coverage(results, "dmp")["rpe"], c["rpe"]["coverage"][:, -1])
    sources = run_sources(results, "dmp")
    assert len(sources) == 6 and sources[0]["history_sha256"] == results["groups"]["dmp"]["rpe"]["history_sha256"][0]
    write_results(tmp_path / "out" / "results.json", results)
    assert load_results(tmp_path / "out" / "results.json") == json.loads(json.dumps(results))
    again, source = run_arrays(results, "dmp", "rge-efr", 1)
    np.testing.assert_array_equal(again["ball"], arrays["ball"])
    assert source["path"] == entry["runs"][1]


def test_the_runs_numerics_platform_is_carried_and_read_from_the_records_for_an_older_manifest(campaign):
    path = campaign / MANIFEST_FILE
    original = path.read_text()
    manifest = json.loads(original)
    results = aggregate(path)
    assert results["campaign_numerics"] == manifest["numerics"] and manifest["numerics"]["uniform"] is True
    try:
        path.write_text(json.dumps({k: v for k, v in manifest.items() if k != "numerics"}))
        assert aggregate(path)["campaign_numerics"] == manifest["numerics"]
    finally:
        path.write_text(original)


def test_a_run_corrupted_after_the_campaign_stops_the_aggregation(campaign, tmp_path):
    manifest = json.loads((campaign / MANIFEST_FILE).read_text())
    history = campaign / manifest["runs"][2]["path"] / "history.npz"
    original = history.read_bytes()
    try:
        history.write_bytes(original[: len(original) // 2])
        with pytest.raises(ResultsError, match=f"run {manifest['runs'][2]['path']} is unusable"):
            aggregate(campaign / MANIFEST_FILE)
    finally:
        history.write_bytes(original)


def test_a_run_that_changed_since_the_manifest_is_refused(campaign, tmp_path):
    manifest = json.loads((campaign / MANIFEST_FILE).read_text())
    manifest["runs"][0]["history_sha256"] = "0" * 64
    (tmp_path / "runs").symlink_to(campaign / "runs")
    (tmp_path / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(ResultsError, match="changed since the campaign listed it"):
        aggregate(tmp_path / MANIFEST_FILE)


@pytest.mark.parametrize("content, message", [(None, "no such campaign manifest (run the campaign first)"),
                                              ("{", "not a valid campaign manifest"),
                                              ("[]", "not a campaign manifest (no 'runs')"),
                                              ('{"format": 1, "name": "r", "runs": []}',
                                               "manifest format 1, expected 2")])  # fmt: skip
def test_bad_manifests(tmp_path, content, message):
    path = tmp_path / MANIFEST_FILE
    if content is not None:
        path.write_text(content)
    with pytest.raises(ManifestError) as err:  # the manifest's own format refuses it, naming the file
        aggregate(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_bad_results_files(tmp_path):
    with pytest.raises(ResultsError, match="no results file"):
        load_results(tmp_path / "nope.json")
    (tmp_path / "r.json").write_text('{"format": 99}')
    with pytest.raises(ResultsError, match="not an imgep results file"):
        load_results(tmp_path / "r.json")
