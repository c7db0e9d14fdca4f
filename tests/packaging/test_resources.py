"""Where the shipped data is found (workbench.resources): schemas, sample logs and models, in a
checkout and in an installed layout alike, and how derived logs name shipped models.

Nothing here builds a wheel (the CI step .ci/wheel_smoke.sh does); the layout of an installed
wheel is laid out by hand in a temporary folder instead.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from workbench import resources
from workbench.errors import ModelError, SettingError

REPO = Path(__file__).resolve().parents[2]
SHIPPED = (REPO / "sample_logs" / "models" / "dave2-de5").is_dir()
needs_models = pytest.mark.skipif(not SHIPPED, reason="sample_logs/models not generated")

# Loads a schema through the loader and says where it came from (run in a child interpreter).
PROBE = (
    "import json, workbench; from workbench.io import schemas; "
    "print(json.dumps({'package': workbench.__file__, 'dir': str(schemas.SCHEMA_DIR), "
    "'bytes': schemas.schema_bytes('workbench.Score').decode()}))"
)


def _installed_layout(tmp_path: Path, with_schemas: bool) -> Path:
    """A site-packages-like folder: a copy of the workbench package and, as a wheel lays it
    out, the schemas as package data inside it; no repository anywhere around it."""
    site = tmp_path / "site"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(REPO / "workbench", site / "workbench", ignore=ignore)
    if with_schemas:
        shutil.copytree(REPO / "schemas", site / "workbench" / "schemas", ignore=ignore)
    return site


def _probe(site: Path, cwd: Path) -> subprocess.CompletedProcess:
    # -P: the current folder is not put on sys.path; PYTHONPATH puts `site` ahead of the
    # editable install, so `workbench` is the copy.
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run(
        [sys.executable, "-P", "-c", PROBE], cwd=cwd, env=env, capture_output=True, text=True
    )


def test_the_schema_loader_reads_package_data_without_the_repository(tmp_path):
    site = _installed_layout(tmp_path, with_schemas=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = _probe(site, elsewhere)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    assert Path(found["package"]).is_relative_to(site)
    assert Path(found["dir"]) == site / "workbench" / "schemas"
    assert found["bytes"] == (REPO / "schemas" / "workbench.Score.json").read_text()


def test_without_package_data_the_error_names_both_places(tmp_path):
    site = _installed_layout(tmp_path, with_schemas=False)
    done = _probe(site, tmp_path)
    assert done.returncode == 1
    assert "no 'schemas' folder" in done.stderr
    assert str(site / "workbench" / "schemas") in done.stderr and "source checkout" in done.stderr


def test_in_the_checkout_the_top_level_folders_are_the_data():
    assert resources.schemas_dir() == REPO / "schemas"
    assert resources.sample_logs_dir() == REPO / "sample_logs"
    assert resources.installation()["layout"] == "source checkout"


def test_pyproject_installs_cli_and_data_inside_the_package():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    mapping = project["tool"]["setuptools"]["package-dir"]
    assert mapping == {
        "workbench.cli": "cli",
        "workbench.schemas": "schemas",
        "workbench.sample_logs": "sample_logs",
    }
    module, _, function = project["project"]["scripts"]["workbench"].partition(":")
    assert module == "workbench.cli.main"
    import importlib

    assert callable(getattr(importlib.import_module(module), function))


@needs_models
def test_shipped_models_resolve_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    models = REPO / "sample_logs" / "models"
    assert resources.resolve_model("sample:dave2-de5") == models / "dave2-de5"
    assert resources.resolve_model("sample_logs/models/dave2-de5") == models / "dave2-de5"
    assert resources.resolve_model("sample:dave2-mcd") == models / "dave2-mcd"
    # not shipped: from the current folder; an explicit root: only there
    assert (
        resources.resolve_model("models/mine.safetensors") == tmp_path / "models/mine.safetensors"
    )
    assert resources.resolve_model("sample_logs/models/dave2-de5", tmp_path) == (
        tmp_path / "sample_logs/models/dave2-de5"
    )
    assert resources.resolve_model("/abs/model.safetensors") == Path("/abs/model.safetensors")
    with pytest.raises(
        ModelError, match=r"sample:nope.*shipped: sample:dave2-de5, sample:dave2-mcd"
    ):
        resources.resolve_model("sample:nope")
    with pytest.raises(ModelError, match="no such shipped model"):
        resources.resolve_model("sample:../models/dave2-de5")


@needs_models
def test_derived_logs_record_shipped_models_the_same_from_every_folder(tmp_path, monkeypatch):
    from workbench.pipeline.score import model_hashes
    from workbench.scoring import parse_scorer_spec

    spec = parse_scorer_spec("deep_ensemble")
    here = model_hashes(spec, None)
    monkeypatch.chdir(tmp_path)
    assert (
        model_hashes(spec, None)
        == here
        == model_hashes(parse_scorer_spec("deep_ensemble:model=sample:dave2-de5"), None)
    )
    assert sorted(here) == [f"sample:dave2-de5/member_0{i}.safetensors" for i in range(5)]
    # a model of the user's is named relative to the current folder
    own = tmp_path / "mine" / "m.safetensors"
    own.parent.mkdir()
    shutil.copy(REPO / "sample_logs/models/dave2-mcd.safetensors", own)
    shutil.copy(REPO / "sample_logs/models/dave2-mcd.json", own.with_suffix(".json"))
    assert list(model_hashes(parse_scorer_spec("mc_dropout:model=mine/m.safetensors"), None)) == [
        "mine/m.safetensors"
    ]


def test_info_without_a_log_says_where_the_data_is():
    from workbench.cli.main import app

    result = CliRunner().invoke(app, ["info", "--json"])
    assert result.exit_code == 0, result.output
    found = json.loads(result.output)
    assert found["schemas"] == str(REPO / "schemas")
    assert "workbench.SimulationMetadata" in found["schema_names"]
    human = CliRunner().invoke(app, ["info"])
    assert human.exit_code == 0 and f"schemas      {REPO / 'schemas'}" in human.output


def test_samples_copies_once_and_never_overwrites(tmp_path):
    from workbench.cli.main import app
    from workbench.pipeline.samples import copy_samples

    source = tmp_path / "shipped"
    (source / "models" / "ens").mkdir(parents=True)
    (source / "a.mcap").write_bytes(b"log")
    (source / "models" / "ens" / "member_00.safetensors").write_bytes(b"weights")
    (source / ".workbench-cache").mkdir()
    (source / ".workbench-cache" / "x.parquet").write_bytes(b"cache")
    out = tmp_path / "copy"
    first = copy_samples(out, source)
    assert sorted(p.relative_to(out).as_posix() for p in first.copied) == [
        "a.mcap",
        "models/ens/member_00.safetensors",
    ]
    assert (out / "a.mcap").read_bytes() == b"log" and not (out / ".workbench-cache").exists()
    again = copy_samples(out, source)
    assert again.copied == [] and len(again.up_to_date) == 2
    (out / "a.mcap").write_bytes(b"edited by the user")
    with pytest.raises(SettingError, match="a.mcap: already there with other content"):
        copy_samples(out, source)
    assert (out / "a.mcap").read_bytes() == b"edited by the user"
    with pytest.raises(SettingError, match="shipped sample data itself"):
        copy_samples(source, source)
    if SHIPPED:
        result = CliRunner().invoke(app, ["samples", "--out", str(tmp_path / "samples")])
        assert result.exit_code == 0, result.output
        assert (tmp_path / "samples" / "udacity-example" / "driving_log.csv").is_file()
        assert (tmp_path / "samples" / "models" / "dave2-de5" / "member_04.safetensors").is_file()


@needs_models
def test_simulate_drives_with_a_shipped_model_from_any_folder(tmp_path, monkeypatch):
    from workbench.cli.main import app
    from workbench.io.mcap_log import LogReader

    monkeypatch.chdir(tmp_path)
    for i, driver in enumerate(("sample:dave2-de5", "sample_logs/models/dave2-de5")):
        args = ["simulate", "--driver", driver, "--duration", "0.5", "--out", f"{i}.mcap", "-q"]
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
        with LogReader(tmp_path / f"{i}.mcap") as log:
            assert log.simulation().driving_model == "dave2-de5"
    result = CliRunner().invoke(app, ["simulate", "--driver", "sample:nope", "--out", "n.mcap"])
    assert result.exit_code == 1 and "no such shipped model" in result.output
