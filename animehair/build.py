"""`animehair build`: the whole data path in memory per partition, same functions as DVC.

An entry point: it composes the stages. The per-hairstyle chain is read off the stage
modules' specs (``stages.<name>.SPEC``): it starts at the stage that reads input files
and follows each spec's ``upstream``, so a new stage module joins the chain by naming
its upstream.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import logging
import pkgutil
from contextlib import nullcontext
from pathlib import Path

import numpy as np

import stages
from pipeline.dataset.records import Rejected
from pipeline.run.executor import shared_cluster
from pipeline.run.io import remove_tree
from pipeline.run.layout import POINTCLOUDS_DIR
from pipeline.run.params import Params
from pipeline.run.runner import SourceFile, StageSpec, apply_chain, run_files

log = logging.getLogger(__name__)


@functools.cache
def stage_specs() -> dict[str, StageSpec]:
    """The spec of every per-hairstyle stage module, by name."""
    specs = {}
    for info in pkgutil.iter_modules(stages.__path__):
        if info.ispkg:  # a stage is one module; a package (the generator) is not one
            continue
        module = importlib.import_module(f"stages.{info.name}")
        spec = getattr(module, "SPEC", None)
        if isinstance(spec, StageSpec):
            specs[spec.name] = spec
    return specs


def chain(upto: str | None = None) -> tuple[StageSpec, ...]:
    """The per-hairstyle stages in order, from reading a file to ``upto`` (default: the
    last one)."""
    specs = stage_specs()
    heads = [s for s in specs.values() if s.upstream is None]
    if len(heads) != 1:
        raise RuntimeError(f"expected one stage that reads input files, found {heads}")
    order = [heads[0]]
    while order[-1].name != upto:
        nxt = [s for s in specs.values() if s.upstream == order[-1].name]
        if len(nxt) > 1:
            raise RuntimeError(f"stages {[s.name for s in nxt]} share one upstream")
        if not nxt:
            if upto is not None:
                raise KeyError(f"no stage {upto!r} downstream of {order[0].name}")
            break
        order.append(nxt[0])
    return tuple(order)


def build(
    input_dir: str | Path, out: str | Path, params: Params, *, pointclouds: bool = True
) -> dict:
    """extract -> ... -> parameterize per partition, then shards (+ point clouds) into
    ``out``. The point clouds of each shard row group are sampled on the workers as the
    shards pass writes the group (:func:`stages.pointclouds.cloud_stream`)."""
    from stages.pointclouds import cloud_stream
    from stages.shards import build_shards

    out = Path(out)
    params = dataclasses.replace(
        params, input=dataclasses.replace(params.input, dir=str(input_dir))
    )
    work = out / "work"
    with shared_cluster(params.execution, warm=warm_worker) as execution:
        params = dataclasses.replace(params, execution=execution)
        run_files(params, work / "parameterized", chain(), keep_claims=True)
        clouds = cloud_stream(out, out / POINTCLOUDS_DIR, params) if pointclouds else nullcontext()
        with clouds as on_group:
            metrics = build_shards(work / "parameterized", out, params, on_group=on_group)
            remove_tree(work)  # while the workers sample the last groups' clouds
    return metrics


def warm_worker() -> None:
    """The imports of a worker's first task, done before it: every stage module (numpy,
    scipy, pyarrow). Not pandas: the tasks build and read their Arrow arrays without it
    (:mod:`pipeline.dataset.arrow`)."""
    chain()


def reference_mesh(path: str | Path, source: str, params: Params):
    """The valid-card triangles of a source file, as the data path sees them.

    Returns
    -------
    (vertices (v, 3) float64, faces (f, 3) int64, all hair triangles: int), or None when
    the file is rejected before its cards are found.
    """
    from stages.units import valid_card_faces

    comps = apply_chain(SourceFile(Path(path), source), chain(upto="split"), params)
    if isinstance(comps, Rejected):
        return None
    faces = valid_card_faces(comps, min_rings=params.units.min_rings)
    return comps.vertices, faces, int(len(comps.faces))


def source_meshes(input_dir: str | Path, params: Params, report: list[dict]):
    """The report page's ``rejected_meshes`` for a build that kept no stage artifacts:
    each wanted file of ``report`` read again from ``input_dir`` up to the split."""

    def meshes(ids: set[str]):
        seen = set()
        for row in report:
            if row["hairstyle_id"] not in ids or row["hairstyle_id"] in seen:
                continue
            seen.add(row["hairstyle_id"])
            path = Path(input_dir) / row["source"]
            comps = apply_chain(SourceFile(path, row["source"]), chain(upto="split"), params)
            if not isinstance(comps, Rejected):
                yield comps

    return meshes


def reference_surface(input_dir: str | Path, params: Params):
    """A ``reference(hairstyle, n, seed) -> (n, 3) points | None`` over the original
    files under ``input_dir`` (for :func:`model.evaluate.evaluate`)."""
    from pipeline.geometry.surface import sample_points

    def reference(h, n: int, seed: int) -> tuple[np.ndarray, int] | None:
        mesh = reference_mesh(Path(input_dir) / h.ident.source, h.ident.source, params)
        if mesh is None or len(mesh[1]) == 0:
            return None
        return sample_points(mesh[0], mesh[1], n, seed), mesh[2]

    return reference


def render_preview(corpus: str | Path, names: list[str], out: str | Path, params: Params) -> Path:
    """Front / side / top renders of some corpus characters as the pipeline reads them
    (extract -> merge -> split), one column each: each card its own colour, the head in
    grey for scale."""
    import json

    from pipeline.dataset.render import render_characters

    rows = []
    for name in names:
        comps = apply_chain(SourceFile(Path(corpus) / name, name), chain(upto="split"), params)
        if isinstance(comps, Rejected):
            raise ValueError(f"{name}: {comps.reason} at {comps.stage} ({comps.message})")
        truth = json.loads((Path(corpus) / name).with_suffix(".truth.json").read_text())
        n = len(comps.component_watertight)
        rows.append(
            (
                f"{truth.get('style', truth['kind'])}, {n} cards",
                comps.vertices,
                comps.faces,
                comps.face_component,
                (np.asarray(truth["head_center"]), float(truth["head_radius"])),
            )
        )
    return render_characters(rows, out, by_column=True, dpi=70)
