"""Extract speed: characters per second per core, against trimesh's glTF loader.

    python -m benchmarks.extract [--n 200]

Both read the same generated .vrm files in this one process (one core). trimesh is the
baseline a user would reach for; it loads every mesh of the character and applies the
scene graph, where extract decodes only the hair primitives.
"""

from __future__ import annotations

import trimesh

from benchmarks.common import Timer, corpus, parser
from pipeline.run.io import input_files
from pipeline.run.params import default_params
from stages.extract import extract_file


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=200)
    args = ap.parse_args()
    root = corpus(args.n)
    files = input_files(root)
    p = default_params().extract
    ours, base = Timer(), Timer()
    for f in files:  # warm the page cache
        (root / f).read_bytes()
    with ours:
        out = [extract_file(root / f, f, p) for f in files]
    readable = [f for f, o in zip(files, out, strict=True) if hasattr(o, "vertices")]
    with base:
        for f in readable:
            with open(root / f, "rb") as fh:
                trimesh.load(fh, file_type="glb", force="scene", process=False)
    ours_ok = Timer()
    with ours_ok:
        for f in readable:
            extract_file(root / f, f, p)
    ok = sum(hasattr(o, "vertices") for o in out)
    print(f"files: {len(files)} ({ok} with hair)")
    print(
        f"extract  : {len(files) / ours.total:8.1f} characters/s/core  ({1000 * ours.total / len(files):.2f} ms each)"
    )
    print(
        f"trimesh  : {len(readable) / base.total:8.1f} characters/s/core  (baseline, the {len(readable)} readable files)"
    )
    print(
        f"ratio    : {base.total / ours_ok.total:8.2f}x faster than trimesh.load on the same files"
    )
    print("target   :    200 characters/s/core")


if __name__ == "__main__":
    main()
