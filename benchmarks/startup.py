"""Start-up of `animehair build`: seconds from launch to the first read of its input.

    python -m benchmarks.startup [--launches 8]

Launches ``animehair build DIR --out OUT --workers -1`` on a folder of one real hair-only
file (``../shared/real-vroid/hair_Vita.vrm``; a generated character when that folder is
absent) ``--launches`` times. An audit hook, installed through a ``sitecustomize`` on the
child's ``PYTHONPATH``, notes when the input file is first opened and which heavy
packages are imported by then. Prints each launch, then the medians: time to the first
read (issue 12's target: 0.5 s) and to the end of the 1-file build.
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
        first, total = [], []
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
            print(
                f"launch {i}: first read {first[-1]:.3f} s, done {total[-1]:.3f} s; "
                f"imported by then: {', '.join(json.loads(hit.group(2))) or 'none of ' + str(HEAVY)}"
            )
        print(
            f"median of {args.launches}: first read {statistics.median(first):.3f} s "
            f"(range {min(first):.3f}-{max(first):.3f}; target 0.5 s), "
            f"1-file build {statistics.median(total):.3f} s"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
