"""The `animehair` command line: the data path, its outputs, and the model."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
from pathlib import Path

from pipeline.run.errors import VERBOSE_ENV, UserError, existing_dir, one_line
from pipeline.run.layout import require_shards
from pipeline.run.params import DEFAULT_PARAMS, Params, load_params
from schemas import Status


def _params(args) -> Params:
    params = load_params(args.params)
    execution = params.execution
    if getattr(args, "workers", None) is not None:
        execution = dataclasses.replace(execution, workers=args.workers)
    if getattr(args, "scheduler", None):
        execution = dataclasses.replace(execution, scheduler=args.scheduler)
    return dataclasses.replace(params, execution=execution)


def cmd_synth(args) -> int:
    from animehair.build import render_preview
    from stages.synthesize import synthesize

    params = _params(args)
    sp = dataclasses.replace(params.synthesize, n=args.n, seed=args.seed)
    truths = synthesize(args.out, sp)
    if args.preview:  # the first accepted character of each style
        first = {}
        for t in truths:
            if t["status"] == Status.ACCEPTED and t["kind"] == "clean":
                first.setdefault(t["style"], t["file"])
        render_preview(args.out, [first[s] for s in sorted(first)], args.preview, params)
    kinds: dict[str, int] = {}
    for t in truths:
        kind = getattr(t["kind"], "value", t["kind"])
        kinds[kind] = kinds.get(kind, 0) + 1
    counts = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
    print(f"wrote {len(truths)} characters to {args.out} ({counts})")  # noqa: T201
    return 0


def cmd_extract(args) -> int:
    from animehair.build import chain
    from pipeline.run.io import read_report
    from pipeline.run.layout import stage_parts
    from pipeline.run.runner import run_files

    params = _params(args)
    params = dataclasses.replace(
        params, input=dataclasses.replace(params.input, dir=args.input_dir)
    )
    out = run_files(params, args.out, chain(upto="extract"))
    rows = read_report(out)
    n_ok = sum(pq_rows(p) for p in stage_parts(out))
    print(f"{n_ok} hair meshes, {len(rows)} rejected -> {out}")  # noqa: T201
    return 0


def pq_rows(path) -> int:
    import pyarrow.parquet as pq

    return pq.ParquetFile(path).metadata.num_rows


def cmd_build(args) -> int:
    from animehair.build import build

    metrics = build(args.input_dir, args.out, _params(args), pointclouds=not args.no_pointclouds)
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


def cmd_mesh(args) -> int:
    from pipeline.dataset.export import export_mesh, hairstyle_mesh
    from pipeline.dataset.readers import find_hairstyle

    h = find_hairstyle(require_shards(args.shards), args.id)
    mesh = hairstyle_mesh(h, triangles=args.triangles)
    export_mesh(mesh, args.out, colors=not args.no_colors)
    print(f"{args.id}: {len(h.card_length)} cards, {len(mesh.faces)} triangles -> {args.out}")  # noqa: T201
    return 0


def cmd_stats(args) -> int:
    from pipeline.dataset.statistics import compute_stats, format_table
    from pipeline.run.layout import report_path

    report = args.report or report_path(require_shards(args.shards))
    summary = compute_stats(args.shards, report=report, plot_dir=args.plots)
    print(format_table(summary))  # noqa: T201
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


def cmd_report(args) -> int:
    from pipeline.dataset.html_report import PER_PAGE, write_report_page

    params = _params(args)
    per_page = args.per_page or PER_PAGE
    shards = require_shards(args.shards)
    meshes = None
    if args.input_dir:
        from animehair.build import source_meshes
        from pipeline.run.errors import existing_dir
        from pipeline.run.io import read_report

        meshes = source_meshes(
            existing_dir(args.input_dir, "input folder"), params, read_report(shards)
        )
    page = write_report_page(
        shards, args.out, params.execution, per_page=per_page, rejected_meshes=meshes
    )
    print(f"report: {page}")  # noqa: T201
    return 0


def cmd_export(args) -> int:
    from animehair.charm_format import export_charm

    counts = export_charm(require_shards(args.shards), args.out, clouds=args.pointclouds)
    print(f"{sum(counts.values())} hairstyles ({counts}) -> {args.out}")  # noqa: T201
    return 0


def cmd_import(args) -> int:
    from animehair.charm_format import import_charm

    metrics = import_charm(existing_dir(args.folder, "folder"), args.out, _params(args))
    print(json.dumps(metrics, indent=2))  # noqa: T201
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Subcommands; `train`, `sample` and `evaluate` hand their arguments to model/."""
    ap = argparse.ArgumentParser(prog="animehair", description=__doc__)
    ap.add_argument(
        "--params", default=str(DEFAULT_PARAMS), help="params.yaml to read (default: ./params.yaml)"
    )
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="command", required=True)

    def parallel(p):
        p.add_argument(
            "--workers", type=int, help="Dask worker processes (0: one per core, -1: in-process)"
        )
        p.add_argument("--scheduler", help="address of an existing Dask scheduler")

    p = sub.add_parser("synth", help="generate the embedded VRoid-style corpus")
    p.add_argument("--out", required=True)
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--preview", help="also render a PNG of one accepted character per style")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("extract", help="hair meshes of a folder of .vrm/.glb/.gltf characters")
    p.add_argument("input_dir")
    p.add_argument("--out", required=True)
    parallel(p)
    p.set_defaults(func=cmd_extract)

    p = sub.add_parser("build", help="the whole data path: characters -> shards, report, metrics")
    p.add_argument("input_dir")
    p.add_argument("--out", required=True)
    p.add_argument("--no-pointclouds", action="store_true", help="skip the point-cloud shards")
    parallel(p)
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("mesh", help="rebuild one hairstyle as GLB / OBJ / PLY")
    p.add_argument("shards")
    p.add_argument("--id", required=True)
    p.add_argument("--out", required=True)
    p.add_argument(
        "--triangles", action="store_true", help="triangle cards as their original triangles"
    )
    p.add_argument("--no-colors", action="store_true")
    p.set_defaults(func=cmd_mesh)

    p = sub.add_parser("stats", help="statistics of a shards folder (table + PNG histograms)")
    p.add_argument("shards")
    p.add_argument("--plots", help="folder for histograms.png and per-histogram CSVs")
    p.add_argument("--report", help="report.parquet (default: next to the shards)")
    p.add_argument("--json", help="also write the summary as JSON")
    p.set_defaults(func=cmd_stats)

    p = sub.add_parser("report", help="an HTML page of a shards folder: summary, gallery, rejects")
    p.add_argument("shards")
    p.add_argument("--out", required=True, help="folder for index.html and its pictures")
    p.add_argument("--per-page", type=int, help="hairstyles per gallery page (default 60)")
    p.add_argument(
        "--input-dir", help="the characters it was built from: the rejected files' hair in 3D"
    )
    parallel(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("export", help="shards in another format: the official CHARM files")
    p.add_argument("shards")
    p.add_argument("out")
    p.add_argument("--format", choices=["charm"], required=True)
    p.add_argument("--pointclouds", help="point-cloud folder (default: beside the shards)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("import", help="a folder of official CHARM hair.json files -> shards")
    p.add_argument("folder")
    p.add_argument("--out", required=True)
    p.add_argument("--format", choices=["charm"], required=True)
    p.set_defaults(func=cmd_import)

    # listed here for --help; their own parsers (in model/) read the arguments
    for name, text in MODEL_HELP.items():
        sub.add_parser(name, help=f"{text} (animehair {name} --help)", add_help=False)
    return ap


#: subcommands with parsers of their own
MODEL_COMMANDS = {
    "train": "model.train",
    "sample": "animehair.sample",
    "evaluate": "model.evaluate",
}
MODEL_HELP = {
    "train": "train the transformer on shards and point clouds",
    "sample": "generate a hairstyle from a point cloud with a trained checkpoint",
    "evaluate": "score a checkpoint on test hairstyles beside the baselines",
}


def _global_flags(argv: list[str]) -> tuple[bool, list[str]]:
    """``-v`` anywhere before the command or in it, and the rest of the arguments."""
    verbose = any(a in ("-v", "--verbose") for a in argv)
    return verbose, [a for a in argv if a not in ("-v", "--verbose")]


def _run(argv: list[str]) -> int:
    if argv and argv[0] == "evaluate":
        from animehair.build import reference_surface
        from model.evaluate import main as evaluate_main

        return evaluate_main(argv[1:], reference_for=reference_surface)
    if argv and argv[0] in MODEL_COMMANDS:
        import importlib

        return importlib.import_module(MODEL_COMMANDS[argv[0]]).main(argv[1:])
    args = build_parser().parse_args(argv)
    load_params(args.params)  # a bad params file is named before anything runs
    return args.func(args)


def main(argv: list[str] | None = None) -> int:
    """A mistake (a bad path, param, id or preset) is one line and exit 2; ``-v`` shows
    its traceback, and the debug log."""
    verbose, argv = _global_flags(sys.argv[1:] if argv is None else list(argv))
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return _run(argv)
    except UserError as exc:
        if verbose or os.environ.get(VERBOSE_ENV):
            raise
        print(one_line("animehair", exc), file=sys.stderr)  # noqa: T201
        return 2


if __name__ == "__main__":
    sys.exit(main())
