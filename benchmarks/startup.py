"""Start-up of `animehair build`: seconds from launch to the first read of its input.

    python -m benchmarks.startup [--launches 8]

Launches ``animehair build DIR --out OUT --workers -1`` on a folder of one real hair-only
file (``../shared/real-vroid/hair_Vita.vrm``; a generated character when that folder is
absent) ``--launches`` times. An audit hook, installed through a ``sitecustomize`` on the
child's ``PYTHONPATH``, notes when the input file is first opened and which heavy
packages are imported by then. Prints each launch, then the medians: time to the first
read (the target: 0.5 s) and to the end of the 1-file build.

The baseline, launched as often and alternated with the builds (this kind of machine's
speed swings between minutes): a process that only imports the libraries the first
file's chain runs on (:data:`FLOOR_IMPORTS`: numpy, scipy's graphs and banded solver,
pyarrow's Parquet), and a bare interpreter, each timed from launch to the end of its
imports. What the first read takes beyond that floor is the project's own part of the
start-up.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import REAL_VROID, corpus, parser

HEAVY = ("torch", "open3d", "matplotlib", "dask", "distributed", "pandas", "scipy", "trimesh")

#: what the stages of the first file import from other packages (extract -> parameterize:
#: numpy; merge, split and units: scipy's sparse graphs; parameterize: scipy.linalg's
#: banded solver; the part written: pyarrow's Parquet)
FLOOR_IMPORTS = "import numpy, scipy.sparse.csgraph, scipy.linalg, pyarrow.parquet"

HOOK = """
import json, os, sys, time
_T0 = float(os.environ["ANIMEHAIR_T0"])
_NAME = os.environ["ANIMEHAIR_INPUT"]
def _hook(event, args):
    if event == "open" and str(args[0]).endswith(_NAME) and not getattr(_hook, "seen", 0):
        _hook.seen = 1
        heavy = [m for m in json.loads(os.environ["ANIMEHAIR_HEAVY"]) if m in sys.modules]
        sys.stderr.write(f"\\nFIRSTREAD {time.time() - _T0:.4f} {json.dumps(heavy)}\\n")
sys.addaudithook(_hook)
"""


def _imported(imports: str) -> float:
    """Seconds from launching a Python that runs ``imports`` to the end of them (not to
    its exit: tearing the modules down is no part of a start-up)."""
    t0 = time.time()
    code = f"{imports}\nimport time\nprint(repr(time.time()))"
    run = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(run.stdout.split()[-1]) - t0


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--launches", type=int, default=8)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="animehair-startup-"))
    try:
        src = REAL_VROID / "hair_Vita.vrm"
        if not src.exists():
            root = corpus(1, clean=True)
            src = next(p for p in sorted(root.iterdir()) if p.suffix == ".vrm")
        (work / "in").mkdir()
        shutil.copy(src, work / "in" / src.name)
        (work / "hook").mkdir()
        (work / "hook" / "sitecustomize.py").write_text(HOOK)
        exe = Path(sys.executable).with_name("animehair")
        first, total, floor, bare = [], [], [], []
        for i in range(args.launches):
            env = dict(
                os.environ,
                PYTHONPATH=os.pathsep.join([str(work / "hook"), os.environ.get("PYTHONPATH", "")]),
                ANIMEHAIR_INPUT=src.name,
                ANIMEHAIR_HEAVY=json.dumps(HEAVY),
            )
            shutil.rmtree(work / "out", ignore_errors=True)
            t0 = time.time()
            env["ANIMEHAIR_T0"] = repr(t0)
            run = subprocess.run(
                [
                    str(exe),
                    "build",
                    str(work / "in"),
                    "--out",
                    str(work / "out"),
                    "--workers",
                    "-1",
                ],
                env=env,
                capture_output=True,
                text=True,
            )
            total.append(time.time() - t0)
            hit = re.search(r"FIRSTREAD ([0-9.]+) (\[.*\])", run.stderr)
            if run.returncode or not hit:
                raise SystemExit(
                    f"launch {i} failed (exit {run.returncode}):\n{run.stderr[-2000:]}"
                )
            first.append(float(hit.group(1)))
            floor.append(_imported(FLOOR_IMPORTS))
            bare.append(_imported(""))
            print(
                f"launch {i}: first read {first[-1]:.3f} s, done {total[-1]:.3f} s; "
                f"imported by then: {', '.join(json.loads(hit.group(2))) or 'none of ' + str(HEAVY)}"
                f"; the libraries alone {floor[-1]:.3f} s, a bare interpreter {bare[-1]:.3f} s"
            )
        med_first, med_floor = statistics.median(first), statistics.median(floor)
        print(
            f"median of {args.launches}: first read {med_first:.3f} s "
            f"(range {min(first):.3f}-{max(first):.3f}; target 0.5 s), "
            f"1-file build {statistics.median(total):.3f} s"
        )
        print(
            f"  baseline, the same launches: the libraries alone ({FLOOR_IMPORTS}) "
            f"{med_floor:.3f} s, a bare interpreter {statistics.median(bare):.3f} s; "
            f"the first read comes {med_first - med_floor:+.3f} s after the libraries' "
            f"floor ({med_first / med_floor:.2f}x it)"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
