"""`dvc repro` in a temporary copy of the project: reruns, skips, push / pull."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from benchmarks.common import copy_project

BIN = Path(sys.executable).parent


def _run(cmd, cwd, **kw):
    env = {**os.environ, "PATH": f"{BIN}:{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, **kw)
    assert res.returncode == 0, f"{cmd} failed:\n{res.stdout}\n{res.stderr}"
    return res.stdout + res.stderr


def _ran(output: str) -> list[str]:
    return [line.split("'")[1] for line in output.splitlines() if line.startswith("Running stage")]


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    dst = copy_project(tmp_path_factory.mktemp("project"))
    params = yaml.safe_load((dst / "params.yaml").read_text())
    params["synthesize"]["n"] = 10
    params["execution"]["workers"] = -1
    params["shards"].update(test_size=1, val_size=1)
    params["train"]["max_steps"] = 3
    params["evaluate"].update(max_hairstyles=1, max_tokens=40)
    (dst / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    _run(["git", "init", "-q"], dst)
    _run(["git", "add", "-A"], dst)
    _run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "copy"], dst)
    return dst


def _set(project: Path, section: str, key: str, value):
    params = yaml.safe_load((project / "params.yaml").read_text())
    params[section][key] = value
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))


def test_repro_runs_everything_then_nothing(project):
    out = _run(["dvc", "repro"], project)
    stages = yaml.safe_load((project / "dvc.yaml").read_text())["stages"]
    assert _ran(out) == list(stages)
    assert (project / "metrics" / "shards.json").exists()
    assert (project / "plots" / "stats" / "histograms.png").exists()
    assert (project / "dvclive" / "metrics.json").exists()
    assert (project / "dvclive" / "plots" / "metrics" / "train" / "loss.tsv").exists()
    assert json.loads((project / "metrics" / "evaluate.json").read_text())["hairstyles"] == 1
    again = _run(["dvc", "repro"], project)
    assert _ran(again) == []
    # the model and its scores again: the same bytes, so dvc.lock stays as it was; the
    # clock's figures go outside every output
    lock = (project / "dvc.lock").read_text()
    for stage in ("train", "evaluate"):
        _run(["dvc", "repro", "-f", "-s", stage], project)
    assert (project / "dvc.lock").read_text() == lock
    clock = json.loads((project / "data" / "train_clock" / "metrics.json").read_text())
    assert (
        clock["seconds"] > 0 and "seconds" not in (project / "dvclive" / "metrics.json").read_text()
    )
    metrics = _run(["dvc", "metrics", "show"], project)
    assert "accepted" in metrics and "reasons.low_recall" in metrics
    _run(["dvc", "plots", "show", "--out", "plots_html"], project)
    html = (project / "plots_html" / "index.html").read_text()
    assert "hist_width" in html and "histograms.png" in html


def test_a_param_reruns_its_stage_and_those_after(project):
    _set(project, "gates", "max_points", 5000)
    out = _run(["dvc", "repro"], project)
    assert _ran(out)[:1] == ["gates"]
    assert "units" not in _ran(out) and "extract" not in _ran(out)


def test_push_and_pull_with_a_local_remote(project, tmp_path):
    remote = tmp_path / "remote"
    _run(["dvc", "remote", "add", "-d", "--local", "store", str(remote)], project)
    _run(["dvc", "push"], project)
    assert any(remote.rglob("*"))
    shutil.rmtree(project / "data" / "shards")
    shutil.rmtree(project / ".dvc" / "cache")
    _run(["dvc", "pull"], project)
    assert list((project / "data" / "shards" / "shards").glob("*.parquet"))
    assert _ran(_run(["dvc", "repro"], project)) == []


def test_real_input_dir_skips_synthesis(project, real_vroid):
    _set(project, "input", "dir", str(real_vroid))
    # the data path (one accepted file cannot train): synthesize is not upstream any more
    ran = _ran(_run(["dvc", "repro", "stats"], project))
    assert "synthesize" not in ran and "extract" in ran
    import schemas

    rows = schemas.read_table(
        project / "data" / "shards" / "report.parquet", schemas.REPORT_SCHEMA
    ).to_pylist()
    got = {r["source"]: (r["status"], r["reason"]) for r in rows}
    # every file of the folder: low recall is open strips (or, in AvatarSample_A, flat
    # strips beside its 33 cards), never cards lost to the weld
    assert got == {
        "hair_AvatarSample_A.vrm": ("rejected", "low_recall"),
        "hair_AvatarSample_C.vrm": ("rejected", "low_recall"),
        "hair_HairSample_Male.vrm": ("rejected", "low_recall"),
        "hair_Sakurada_Fumiriya.vrm": ("accepted", None),
        "hair_Sendagaya_Shibu_Darkness.vrm": ("accepted", None),
        "hair_Sendagaya_Shino.vrm": ("rejected", "low_recall"),
        "hair_Vita.vrm": ("accepted", None),
        "hair_Vivi.vrm": ("rejected", "low_recall"),
        "unity/alex1151212_avatarsample_a.glb": ("rejected", "low_recall"),
        "unity/annie0329_staff2.glb": ("rejected", "low_recall"),
        "unity/annie0329_vivi.glb": ("rejected", "low_recall"),
        "unity/bedreams_boy.glb": ("accepted", None),
        "unity/dorislin_cici.glb": ("rejected", "low_recall"),
        "unity/frankchen0703_main.glb": ("accepted", None),
        "unity/kalinkonta.glb": ("accepted", None),
        "unity/minz71_n.glb": ("accepted", None),
        "unity/muying_fumi_me.glb": ("accepted", None),
        "unity/nao_light.glb": ("accepted", None),
        "unity/soulcat_gusha.glb": ("rejected", "low_recall"),
        "unity/vita_vroid_0_11.glb": ("accepted", None),
        "unity/vivetta.glb": ("accepted", None),
        "unity/winnie430_winnie.glb": ("accepted", None),
        "unity/xingyi1019_123.glb": ("accepted", None),
        "unity/yeh_chun_yu_chunyu.glb": ("accepted", None),
        "unity/ygdelta_mymodel.glb": ("accepted", None),
    }


def _fails(cmd, cwd) -> str:
    env = {**os.environ, "PATH": f"{BIN}:{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    assert res.returncode != 0, res.stdout
    return res.stdout + res.stderr


def test_a_bad_input_dir_or_param_stops_the_first_stage_with_its_line(project):
    before = (project / "params.yaml").read_text()
    try:
        _set(project, "input", "dir", "/nonexistent")
        # DVC checks the extract stage's deps first and names the missing folder itself
        out = _fails(["dvc", "repro"], project)
        assert "failed to reproduce 'extract'" in out and "'/nonexistent'" in out, out
        assert "Traceback" not in out
        (project / "params.yaml").write_text(before)
        _set(project, "merge", "seam_tolerance", "abc")
        out = _fails(["dvc", "repro"], project)
        assert "merge.seam_tolerance must be a number, got 'abc'" in out, out
        assert "Traceback" not in out
    finally:
        (project / "params.yaml").write_text(before)
