"""Every mistake a user can make at the command line is answered by one line that names
it, and a non-zero exit, with no traceback unless ``-v`` asks for it."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from animehair.cli import main
from tests.conftest import SHARED

REFERENCE = SHARED / "charm-reference"


def _params(tmp_path, sections: dict) -> str:
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(sections))
    return str(path)


def _garbage(tmp_path) -> str:
    path = tmp_path / "garbage.safetensors"
    path.write_bytes(b"\xff" * 64)
    return str(path)


#: (name, argv given tmp_path and a build, what the line must say)
ROWS = [
    (
        "build a missing folder",
        lambda t, b: ["build", "/nonexistent", "--out", str(t / "o")],
        "input folder /nonexistent does not exist",
    ),
    (
        "extract a missing folder",
        lambda t, b: ["extract", "/nonexistent", "--out", str(t / "o")],
        "does not exist",
    ),
    ("stats of a folder without shards", lambda t, b: ["stats", "docs"], "docs holds no shards"),
    (
        "report of a folder without shards",
        lambda t, b: ["report", "docs", "--out", str(t / "r")],
        "docs holds no shards",
    ),
    (
        "stats of a missing folder",
        lambda t, b: ["stats", "/nope"],
        "shards folder /nope does not exist",
    ),
    (
        "sample a missing checkpoint",
        lambda t, b: [
            "sample",
            "--checkpoint",
            "/nope.safetensors",
            "--pointcloud",
            "x.ply",
            "--out",
            str(t / "h.json"),
        ],
        "/nope.safetensors",
    ),
    (
        "sample a garbage checkpoint",
        lambda t, b: [
            "sample",
            "--checkpoint",
            _garbage(t),
            "--pointcloud",
            str(t / "x.ply"),
            "--out",
            str(t / "h.json"),
        ],
        "neither safetensors nor a torch checkpoint",
    ),
    (
        "evaluate a missing checkpoint",
        lambda t, b: [
            "evaluate",
            "--checkpoint",
            "/nope",
            "--shards",
            str(b),
            "--out",
            str(t / "e"),
        ],
        "checkpoint /nope does not exist",
    ),
    (
        "evaluate a garbage checkpoint",
        lambda t, b: [
            "evaluate",
            "--checkpoint",
            _garbage(t),
            "--shards",
            str(b),
            "--out",
            str(t / "e"),
        ],
        "neither safetensors nor a torch checkpoint",
    ),
    (
        "mesh an unknown id",
        lambda t, b: ["mesh", str(b), "--id", "nonexist", "--out", str(t / "m.glb")],
        "no hairstyle 'nonexist'",
    ),
    (
        "mesh from a missing folder",
        lambda t, b: ["mesh", "/nope", "--id", "x", "--out", str(t / "m.glb")],
        "shards folder /nope does not exist",
    ),
    (
        "train an unknown preset",
        lambda t, b: [
            "train",
            "--config",
            "nosuchpreset",
            "--shards",
            str(b),
            "--out",
            str(t / "m"),
        ],
        "no preset or config file 'nosuchpreset'",
    ),
    (
        "train on a missing folder",
        lambda t, b: ["train", "--shards", "/nonexistent", "--out", str(t / "m")],
        "shards folder /nonexistent does not exist",
    ),
    (
        "a missing params file",
        lambda t, b: ["--params", "/nope.yaml", "stats", str(b)],
        "params file /nope.yaml does not exist",
    ),
    (
        "a tolerance that is no number",
        lambda t, b: [
            "--params",
            _params(t, {"merge": {"seam_tolerance": "abc"}}),
            "stats",
            str(b),
        ],
        "merge.seam_tolerance must be a number, got 'abc'",
    ),
    (
        "a negative tolerance",
        lambda t, b: ["--params", _params(t, {"merge": {"seam_tolerance": -1.0}}), "stats", str(b)],
        "merge.seam_tolerance must be a positive number",
    ),
    (
        "a share over one",
        lambda t, b: ["--params", _params(t, {"synthesize": {"share_nan": 1.5}}), "stats", str(b)],
        "synthesize.share_nan must be a share in [0, 1]",
    ),
    (
        "a path that is no string",
        lambda t, b: ["--params", _params(t, {"input": {"dir": 3}}), "stats", str(b)],
        "input.dir must be a string",
    ),
    (
        "a misspelt param",
        lambda t, b: ["--params", _params(t, {"merge": {"tolerence": 1e-6}}), "stats", str(b)],
        "merge has no param 'tolerence' (nearest: seam_tolerance",
    ),
    (
        "a misspelt section",
        lambda t, b: ["--params", _params(t, {"mrege": {}}), "stats", str(b)],
        "no section 'mrege' (nearest: merge",
    ),
    (
        "an unknown licence permission",
        lambda t, b: [
            "--params",
            _params(t, {"license": {"require": ["selling"]}}),
            "stats",
            str(b),
        ],
        "unknown permissions",
    ),
    (
        "import a missing folder",
        lambda t, b: ["import", "--format", "charm", "/nope", "--out", str(t / "i")],
        "folder /nope does not exist",
    ),
    (
        "export from a folder without shards",
        lambda t, b: ["export", "--format", "charm", "docs", str(t / "x")],
        "docs holds no shards",
    ),
]


@pytest.mark.parametrize("argv, says", [(r[1], r[2]) for r in ROWS], ids=[r[0] for r in ROWS])
def test_a_mistake_is_one_line(argv, says, tmp_path, built, capsys):
    code = main(argv(tmp_path, built))
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert says in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("animehair: error: ")


def test_verbose_shows_the_traceback_and_a_stage_says_the_same_line(tmp_path):
    cmd = [sys.executable, "-m", "animehair.cli", "build", "/nonexistent", "--out", str(tmp_path)]
    quiet = subprocess.run(cmd, capture_output=True, text=True)
    assert quiet.returncode == 2 and quiet.stderr.strip().splitlines() == [
        "animehair: error: input folder /nonexistent does not exist"
    ]
    loud = subprocess.run([*cmd, "-v"], capture_output=True, text=True)
    assert loud.returncode != 0 and "Traceback" in loud.stderr and "UserError" in loud.stderr
