"""Typed in-memory records that flow stage to stage, and their Arrow tables.

Each record class maps one-to-one onto a schema of :mod:`schemas`; arrays travel as
flattened Arrow lists built from numpy without a Python loop over their values.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

import schemas
from pipeline.dataset import arrow
from pipeline.formats.provenance import UNKNOWN, Provenance
from schemas import STAT_NAMES


def empty_stats() -> dict:
    return dict.fromkeys(STAT_NAMES)


@dataclass(frozen=True)
class Identity:
    """Who a hairstyle is, where it comes from and under which terms, and how its
    coordinates map back to the file's metres: ``metres = normalized / norm_scale +
    norm_center``."""

    hairstyle_id: str
    source: str
    source_sha256: str
    norm_center: np.ndarray  # (3,) float64
    norm_scale: float
    norm_source: str
    prov: Provenance = UNKNOWN


def hairstyle_id(sha256: str) -> str:
    """Stable id of a hairstyle: the first 16 hex digits of its file's sha256."""
    return f"h{sha256[:16]}"


def placeholder_identity(source: str, sha256: str, prov: Provenance = UNKNOWN) -> Identity:
    """Identity of a file rejected before it was normalized."""
    return Identity(
        hairstyle_id(sha256), source, sha256, np.zeros(3), 1.0, schemas.NormSource.HAIR.value, prov
    )


@dataclass(frozen=True)
class HairMesh:
    """Hair triangles of one character in normalized units (extract, merge)."""

    ident: Identity
    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64
    stats: dict = field(default_factory=empty_stats)
    #: (k,) int64, vertices of each run of primitives that share one node transform, in
    #: vertex order; empty: one transform for all (the weld's own output)
    transform_runs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass(frozen=True)
class Components:
    """Faces grouped into edge-connected components, vertices copied per component."""

    ident: Identity
    vertices: np.ndarray  # (n', 3) float64
    faces: np.ndarray  # (m, 3) int64, sorted by component
    vertex_origin: np.ndarray  # (n',) int64, vertex index in the merged mesh
    face_component: np.ndarray  # (m,) int64
    component_watertight: np.ndarray  # (c,) bool
    n_merged_vertices: int
    stats: dict = field(default_factory=empty_stats)


@dataclass(frozen=True)
class Cards:
    """Valid cards as measured rings (units, gates, standardize).

    ``axis_a`` / ``axis_b`` are the two diagonals of a diamond ring, or the base vector
    and the base-midpoint-to-apex vector of a triangle ring; zero on apex points. After
    standardization a triangle's point is its base midpoint and ``axis_b`` is doubled
    (the reflected diamond's second diagonal), ``card_k`` still says 3.
    """

    ident: Identity
    card_length: np.ndarray  # (c,) int64
    card_k: np.ndarray  # (c,) int64
    points: np.ndarray  # (p, 3) float64
    axis_a: np.ndarray  # (p, 3) float64
    axis_b: np.ndarray  # (p, 3) float64
    standardized: bool = False
    stats: dict = field(default_factory=empty_stats)


@dataclass(frozen=True)
class Hairstyle:
    """The final control-point sequence of one hairstyle (the shard row)."""

    ident: Identity
    card_length: np.ndarray  # (c,) int64, in sequence order
    card_shape: list[str]  # (c,) "diamond" | "triangle"
    apex_side: np.ndarray  # (c,) int8
    points: np.ndarray  # (p, 3) float64, root to tip, cards concatenated
    width: np.ndarray  # (p,) float64
    thickness: np.ndarray  # (p,) float64
    split: str = ""
    stats: dict = field(default_factory=empty_stats)


@dataclass(frozen=True)
class Rejected:
    """A file that stops at a stage, with its reason."""

    ident: Identity
    reason: str
    stage: str
    message: str
    stats: dict = field(default_factory=empty_stats)


def report_row(
    ident: Identity,
    *,
    status: str,
    reason: str | None,
    stage: str,
    message: str | None,
    stats: dict,
) -> dict:
    row = {
        "source": ident.source,
        "hairstyle_id": ident.hairstyle_id,
        "status": status,
        "reason": reason,
        "stage": stage,
        "message": message,
        **ident.prov.row(),
    }
    row.update({k: stats.get(k) for k in STAT_NAMES})
    return row


def rejected_row(rej: Rejected) -> dict:
    return report_row(
        rej.ident,
        status=schemas.Status.REJECTED,
        reason=rej.reason,
        stage=rej.stage,
        message=rej.message,
        stats=rej.stats,
    )


# ------------------------------------------------------------------ Arrow conversion


def list_array(arrays: Sequence[np.ndarray], value_type: pa.DataType) -> pa.Array:
    """One Arrow list per array (flattened)."""
    return arrow.array(arrays, pa.list_(value_type))


def list_values(column: pa.ChunkedArray | pa.Array) -> Iterator[np.ndarray]:
    """The numpy values of each list of a list column, in row order (zero-copy where possible)."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    for chunk in chunks:
        offsets = arrow.list_offsets(chunk)
        values = chunk.values
        if pa.types.is_string(values.type):
            vals = values.to_pylist()
            for i in range(len(chunk)):
                yield np.array(vals[offsets[i] : offsets[i + 1]], dtype=object)
            continue
        arr = arrow.to_numpy(values)
        for i in range(len(chunk)):
            yield arr[offsets[i] : offsets[i + 1]]


def _column_lists(table: pa.Table, name: str) -> list[np.ndarray]:
    return list(list_values(table.column(name)))


def _stats_columns(rows: Sequence, schema: pa.Schema) -> dict[str, pa.Array]:
    return {
        k: arrow.array([r.stats.get(k) for r in rows], schema.field(k).type) for k in STAT_NAMES
    }


def _identity_columns(idents: Sequence[Identity], schema: pa.Schema) -> dict[str, pa.Array]:
    return {
        "hairstyle_id": arrow.array([i.hairstyle_id for i in idents], pa.string()),
        "source": arrow.array([i.source for i in idents], pa.string()),
        "source_sha256": arrow.array([i.source_sha256 for i in idents], pa.string()),
        "norm_center": list_array([i.norm_center for i in idents], pa.float64()),
        "norm_scale": arrow.array([i.norm_scale for i in idents], pa.float64()),
        "norm_source": arrow.array([i.norm_source for i in idents], pa.string()),
        **{
            f.name: arrow.array([getattr(i.prov, f.name) for i in idents], f.type)
            for f in schemas.PROVENANCE_FIELDS
        },
    }


def _read_provenance(table: pa.Table) -> list[Provenance]:
    cols = {k: table.column(k).to_pylist() for k in schemas.PROVENANCE_NAMES}
    return [Provenance(**{k: cols[k][i] for k in cols}) for i in range(table.num_rows)]


def _read_identities(table: pa.Table) -> list[Identity]:
    centers = _column_lists(table, "norm_center")
    cols = {k: table.column(k).to_pylist() for k in ("hairstyle_id", "source", "source_sha256")}
    scales = table.column("norm_scale").to_pylist()
    srcs = table.column("norm_source").to_pylist()
    provs = _read_provenance(table)
    return [
        Identity(
            cols["hairstyle_id"][i],
            cols["source"][i],
            cols["source_sha256"][i],
            np.array(centers[i], dtype=np.float64),
            scales[i],
            srcs[i],
            provs[i],
        )
        for i in range(table.num_rows)
    ]


def _read_stats(table: pa.Table) -> list[dict]:
    cols = {k: table.column(k).to_pylist() for k in STAT_NAMES}
    return [{k: cols[k][i] for k in STAT_NAMES} for i in range(table.num_rows)]


def _table(columns: dict[str, pa.Array], schema: pa.Schema) -> pa.Table:
    return pa.Table.from_arrays([columns[f.name] for f in schema], schema=schema)


def hair_meshes_to_table(rows: Sequence[HairMesh]) -> pa.Table:
    s = schemas.HAIR_MESH_SCHEMA
    cols = _identity_columns([r.ident for r in rows], s)
    cols["vertices"] = list_array([r.vertices for r in rows], pa.float64())
    cols["faces"] = list_array([r.faces for r in rows], pa.int32())
    cols["transform_runs"] = list_array([r.transform_runs for r in rows], pa.int32())
    cols.update(_stats_columns(rows, s))
    return _table(cols, s)


def hair_meshes_from_table(table: pa.Table) -> list[HairMesh]:
    verts = _column_lists(table, "vertices")
    faces = _column_lists(table, "faces")
    runs = _column_lists(table, "transform_runs")
    return [
        HairMesh(
            ident,
            verts[i].reshape(-1, 3).astype(np.float64),
            faces[i].reshape(-1, 3).astype(np.int64),
            stats,
            runs[i].astype(np.int64),
        )
        for i, (ident, stats) in enumerate(
            zip(_read_identities(table), _read_stats(table), strict=True)
        )
    ]


def components_to_table(rows: Sequence[Components]) -> pa.Table:
    s = schemas.COMPONENTS_SCHEMA
    cols = _identity_columns([r.ident for r in rows], s)
    cols["vertices"] = list_array([r.vertices for r in rows], pa.float64())
    cols["faces"] = list_array([r.faces for r in rows], pa.int32())
    cols["vertex_origin"] = list_array([r.vertex_origin for r in rows], pa.int32())
    cols["face_component"] = list_array([r.face_component for r in rows], pa.int32())
    cols["component_watertight"] = list_array([r.component_watertight for r in rows], pa.bool_())
    cols["n_merged_vertices"] = arrow.array([r.n_merged_vertices for r in rows], pa.int64())
    cols.update(_stats_columns(rows, s))
    return _table(cols, s)


def components_from_table(table: pa.Table) -> list[Components]:
    verts = _column_lists(table, "vertices")
    faces = _column_lists(table, "faces")
    origin = _column_lists(table, "vertex_origin")
    fcomp = _column_lists(table, "face_component")
    wt = table.column("component_watertight").to_pylist()
    nmv = table.column("n_merged_vertices").to_pylist()
    out = []
    for i, (ident, stats) in enumerate(
        zip(_read_identities(table), _read_stats(table), strict=True)
    ):
        out.append(
            Components(
                ident,
                verts[i].reshape(-1, 3).astype(np.float64),
                faces[i].reshape(-1, 3).astype(np.int64),
                origin[i].astype(np.int64),
                fcomp[i].astype(np.int64),
                np.asarray(wt[i], dtype=bool),
                int(nmv[i]),
                stats,
            )
        )
    return out


def cards_to_table(rows: Sequence[Cards]) -> pa.Table:
    s = schemas.CARDS_SCHEMA
    cols = _identity_columns([r.ident for r in rows], s)
    cols["card_length"] = list_array([r.card_length for r in rows], pa.int32())
    cols["card_k"] = list_array([r.card_k for r in rows], pa.int8())
    for name in ("points", "axis_a", "axis_b"):
        cols[name] = list_array([getattr(r, name) for r in rows], pa.float64())
    cols["standardized"] = arrow.array([r.standardized for r in rows], pa.bool_())
    cols.update(_stats_columns(rows, s))
    return _table(cols, s)


def cards_from_table(table: pa.Table) -> list[Cards]:
    lens = _column_lists(table, "card_length")
    ks = _column_lists(table, "card_k")
    arrs = {n: _column_lists(table, n) for n in ("points", "axis_a", "axis_b")}
    std = table.column("standardized").to_pylist()
    return [
        Cards(
            ident,
            lens[i].astype(np.int64),
            ks[i].astype(np.int64),
            *(arrs[n][i].reshape(-1, 3).astype(np.float64) for n in ("points", "axis_a", "axis_b")),
            standardized=bool(std[i]),
            stats=stats,
        )
        for i, (ident, stats) in enumerate(
            zip(_read_identities(table), _read_stats(table), strict=True)
        )
    ]


def hairstyles_to_table(
    rows: Sequence[Hairstyle], schema: pa.Schema = schemas.HAIRSTYLE_SCHEMA
) -> pa.Table:
    """Hairstyle rows as ``HAIRSTYLE_SCHEMA`` (shards) or ``PARAMETERIZED_SCHEMA``."""
    s = schema
    idents = [r.ident for r in rows]
    cols = _identity_columns(idents, s)
    cols["split"] = arrow.array([r.split for r in rows], pa.string())
    cols["n_cards"] = arrow.array([len(r.card_length) for r in rows], pa.int32())
    cols["n_points"] = arrow.array([len(r.points) for r in rows], pa.int32())
    cols["card_length"] = list_array([r.card_length for r in rows], pa.int32())
    cols["card_shape"] = arrow.array([list(r.card_shape) for r in rows], pa.list_(pa.string()))
    cols["apex_side"] = list_array([r.apex_side for r in rows], pa.int8())
    for axis, name in enumerate("xyz"):
        cols[name] = list_array([r.points[:, axis] for r in rows], pa.float32())
    cols["width"] = list_array([r.width for r in rows], pa.float32())
    cols["thickness"] = list_array([r.thickness for r in rows], pa.float32())
    if "recall" in s.names:
        cols.update({k: v for k, v in _stats_columns(rows, s).items() if k not in cols})
    return _table(cols, s)


def hairstyles_from_table(table: pa.Table) -> list[Hairstyle]:
    lens = _column_lists(table, "card_length")
    shapes = table.column("card_shape").to_pylist()
    apex = _column_lists(table, "apex_side")
    xyz = [_column_lists(table, n) for n in "xyz"]
    width = _column_lists(table, "width")
    thick = _column_lists(table, "thickness")
    n = table.num_rows
    splits = table.column("split").to_pylist() if "split" in table.column_names else [""] * n
    stats = _read_stats(table) if "recall" in table.column_names else [empty_stats()] * n
    return [
        Hairstyle(
            ident,
            lens[i].astype(np.int64),
            list(shapes[i]),
            apex[i].astype(np.int8),
            np.stack([xyz[0][i], xyz[1][i], xyz[2][i]], axis=1).astype(np.float64),
            width[i].astype(np.float64),
            thick[i].astype(np.float64),
            splits[i],
            stats[i],
        )
        for i, ident in enumerate(_read_identities(table))
    ]


def with_stats(record, **changes):
    """A copy of a record whose stats carry ``changes`` on top of the old ones."""
    stats = dict(record.stats)
    stats.update(changes)
    return dataclasses.replace(record, stats=stats)
