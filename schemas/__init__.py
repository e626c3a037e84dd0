"""Arrow schemas of every artifact, the reject-reason enum, and validation.

Every table the project writes has an explicit schema here, and every reader goes
through :func:`validate` (or :func:`read_table`), so a foreign or stale file fails
with a message naming the file and the field instead of a KeyError three stages on.
"""

from __future__ import annotations

import enum
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

SCHEMA_VERSION = "1.3"

#: schema-metadata keys
META_SCHEMA_VERSION = b"animehair.schema_version"
META_SCHEMA_NAME = b"animehair.schema"
META_PARAMS_HASH = b"animehair.params_hash"


class Reason(enum.StrEnum):
    """Why an input file was rejected (one per report row)."""

    UNREADABLE = "unreadable"
    NO_HAIR = "no_hair"
    INVALID_GEOMETRY = "invalid_geometry"
    LOW_RECALL = "low_recall"
    OUTLIER_WIDTH_THICKNESS = "outlier_width_thickness"
    TOO_MANY_POINTS = "too_many_points"
    DUPLICATE = "duplicate"
    #: the file killed every worker that tried it (schema 1.1)
    WORKER_CRASHED = "worker_crashed"
    #: its terms lack a permission ``license.require`` names (schema 1.1)
    LICENSE = "license"


class CardCause(enum.StrEnum):
    """Why a component is not a valid card (counted per hairstyle)."""

    OPEN = "open"
    BAD_ENDS = "bad_ends"
    IRREGULAR_RING = "irregular_ring"
    BAD_BAND = "bad_band"
    TOO_SHORT = "too_short"
    #: closed cards stuck together at shared edges, one open component (schema 1.3)
    FUSED = "fused"


#: index order of the causes in the per-card cause codes (0 = valid)
CARD_CAUSES: tuple[CardCause, ...] = tuple(CardCause)


class CardShape(enum.StrEnum):
    """The original shape of a card's repeating unit (``card_shape`` of the shards)."""

    DIAMOND = "diamond"
    TRIANGLE = "triangle"


class Status(enum.StrEnum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"


class NormSource(enum.StrEnum):
    """What gave a hairstyle its frame: the whole character's box, its skeleton's, a
    standard character's for a hair-only file in metres (schema 1.2), or the hair's own
    box (a hair-only file whose size is no plausible hair's in metres)."""

    CHARACTER = "character"
    SKELETON = "skeleton"
    STANDARD = "standard"
    HAIR = "hair"


def _schema(name: str, fields: list[pa.Field]) -> pa.Schema:
    return pa.schema(
        fields,
        metadata={META_SCHEMA_NAME: name.encode(), META_SCHEMA_VERSION: SCHEMA_VERSION.encode()},
    )


_f64_list = pa.list_(pa.float64())
_f32_list = pa.list_(pa.float32())
_i32_list = pa.list_(pa.int32())

#: identity of a hairstyle, carried by every per-hairstyle artifact
#: where a hairstyle comes from and under which terms (pipeline/formats/provenance.py); the
#: permissions are true, false or null (the file does not say)
PROVENANCE_FIELDS = [
    pa.field("title", pa.string()),
    pa.field("authors", pa.string()),
    pa.field("license", pa.string()),
    pa.field("allow_redistribution", pa.bool_()),
    pa.field("allow_modification", pa.bool_()),
    pa.field("allow_commercial", pa.bool_()),
    pa.field("credit_required", pa.bool_()),
    pa.field("license_url", pa.string()),
    pa.field("generator", pa.string()),
]
PROVENANCE_NAMES = tuple(f.name for f in PROVENANCE_FIELDS)

IDENTITY_FIELDS = [
    pa.field("hairstyle_id", pa.string(), nullable=False),
    pa.field("source", pa.string(), nullable=False),
    pa.field("source_sha256", pa.string(), nullable=False),
    pa.field("norm_center", _f64_list, nullable=False),
    pa.field("norm_scale", pa.float64(), nullable=False),
    pa.field("norm_source", pa.string(), nullable=False),
    *PROVENANCE_FIELDS,
]

#: report counters a hairstyle accumulates on its way through the stages
CARD_CAUSE_FIELDS = [pa.field(f"n_cards_{c.value}", pa.int32()) for c in CARD_CAUSES]
STAT_FIELDS = [
    pa.field("n_vertices", pa.int64()),
    pa.field("n_components", pa.int32()),
    pa.field("n_watertight", pa.int32()),
    pa.field("n_cards_valid", pa.int32()),
    pa.field("n_cards_invalid", pa.int32()),
    *CARD_CAUSE_FIELDS,
    pa.field("recall", pa.float64()),
    pa.field("max_width", pa.float64()),
    pa.field("max_thickness", pa.float64()),
    pa.field("n_points", pa.int32()),
]
STAT_NAMES = tuple(f.name for f in STAT_FIELDS)

#: extract and merge: one row per hairstyle, the hair triangles in normalized units
HAIR_MESH_SCHEMA = _schema(
    "hair_mesh",
    [
        *IDENTITY_FIELDS,
        pa.field("vertices", _f64_list, nullable=False),  # (n, 3) flattened
        pa.field("faces", _i32_list, nullable=False),  # (m, 3) flattened
        # vertices of each run that shares one node transform; empty: one (schema 1.3)
        pa.field("transform_runs", _i32_list, nullable=False),
        *STAT_FIELDS,
    ],
)

#: split: vertices duplicated per component; faces labelled by component
COMPONENTS_SCHEMA = _schema(
    "components",
    [
        *IDENTITY_FIELDS,
        pa.field("vertices", _f64_list, nullable=False),  # (n', 3) flattened
        pa.field("faces", _i32_list, nullable=False),  # (m, 3) flattened, sorted by component
        pa.field("vertex_origin", _i32_list, nullable=False),  # (n',) merged vertex index
        pa.field("face_component", _i32_list, nullable=False),  # (m,)
        pa.field("component_watertight", pa.list_(pa.bool_()), nullable=False),  # (c,)
        pa.field("n_merged_vertices", pa.int64(), nullable=False),
        *STAT_FIELDS,
    ],
)

#: units, gates, standardize: the valid cards as rings measured from the mesh
CARDS_SCHEMA = _schema(
    "cards",
    [
        *IDENTITY_FIELDS,
        pa.field("card_length", _i32_list, nullable=False),  # (c,) points per card
        pa.field("card_k", pa.list_(pa.int8()), nullable=False),  # (c,) ring size 3 | 4
        pa.field("points", _f64_list, nullable=False),  # (p, 3) ring centres
        pa.field("axis_a", _f64_list, nullable=False),  # (p, 3) diagonal 1 | base vector
        pa.field("axis_b", _f64_list, nullable=False),  # (p, 3) diagonal 2 | base->apex vector
        pa.field("standardized", pa.bool_(), nullable=False),
        *STAT_FIELDS,
    ],
)

#: parameterize and shards: the shard rows, the README's output schema
HAIRSTYLE_SCHEMA = _schema(
    "hairstyle",
    [
        pa.field("hairstyle_id", pa.string(), nullable=False),
        pa.field("source", pa.string(), nullable=False),
        pa.field("source_sha256", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("n_cards", pa.int32(), nullable=False),
        pa.field("n_points", pa.int32(), nullable=False),
        pa.field("card_length", _i32_list, nullable=False),
        pa.field("card_shape", pa.list_(pa.string()), nullable=False),
        pa.field("apex_side", pa.list_(pa.int8()), nullable=False),
        pa.field("x", _f32_list, nullable=False),
        pa.field("y", _f32_list, nullable=False),
        pa.field("z", _f32_list, nullable=False),
        pa.field("width", _f32_list, nullable=False),
        pa.field("thickness", _f32_list, nullable=False),
        pa.field("norm_center", _f64_list, nullable=False),
        pa.field("norm_scale", pa.float64(), nullable=False),
        pa.field("norm_source", pa.string(), nullable=False),
        *PROVENANCE_FIELDS,
    ],
)

#: unit and meaning of every shard column (the dataset card lists them)
HAIRSTYLE_FIELD_DOCS = {
    "hairstyle_id": ("", "stable id: h + the first 16 hex digits of the source file's sha256"),
    "source": ("", "path of the source file, relative to the input folder"),
    "source_sha256": ("", "sha256 of the source file's bytes"),
    "split": ("", "train, val or test: a function of the geometry hash, so copies never straddle"),
    "n_cards": ("cards", "hair cards of the hairstyle"),
    "n_points": ("points", "control points of all cards"),
    "card_length": ("points", "control points of each card, in sequence order"),
    "card_shape": ("", "original unit shape of each card: diamond or triangle"),
    "apex_side": (
        "",
        "0 for diamonds; for triangles the axis (1 thickness, 2 width) and sign the apex lies on",
    ),
    "x": (
        "normalized",
        "control point x (character box scaled to [-0.5, 0.5]; +x the character's left)",
    ),
    "y": ("normalized", "control point y (up)"),
    "z": ("normalized", "control point z (the character faces +z)"),
    "width": ("normalized", "diagonal of the unit along the solved surface normal"),
    "thickness": ("normalized", "the other diagonal (triangles: twice the height)"),
    "norm_center": ("metres", "centre of the character box in the file's frame"),
    "norm_scale": ("1/metres", "normalized = (metres - norm_center) * norm_scale"),
    "norm_source": (
        "",
        "what gave the box: character, skeleton, standard (hair-only, metres) or hair",
    ),
    "title": ("", "title of the character (VRM meta)"),
    "authors": ("", "authors, '; '-separated (VRM meta, or the glTF asset copyright)"),
    "license": ("", "license name (VRM 0.x licenseName, or the VRM 1.0 license)"),
    "allow_redistribution": ("", "the terms allow redistribution: true, false, null (unknown)"),
    "allow_modification": ("", "the terms allow modification: true, false, null (unknown)"),
    "allow_commercial": ("", "the terms allow commercial use: true, false, null (unknown)"),
    "credit_required": ("", "the terms require credit to the authors: true, false, null"),
    "license_url": ("", "where the license text is"),
    "generator": ("", "the glTF asset generator that wrote the file"),
}

#: parameterize: the hairstyle rows plus the report counters, before splits and dedup
PARAMETERIZED_SCHEMA = _schema(
    "parameterized",
    [
        *(f for f in HAIRSTYLE_SCHEMA if f.name != "split"),
        *(f for f in STAT_FIELDS if f.name not in HAIRSTYLE_SCHEMA.names),
    ],
)

#: one row per input file
REPORT_SCHEMA = _schema(
    "report",
    [
        pa.field("source", pa.string(), nullable=False),
        pa.field("hairstyle_id", pa.string(), nullable=False),
        pa.field("status", pa.string(), nullable=False),
        pa.field("reason", pa.string()),
        pa.field("stage", pa.string(), nullable=False),
        pa.field("message", pa.string()),
        *PROVENANCE_FIELDS,
        *STAT_FIELDS,
    ],
)

#: surface samples of each accepted hairstyle, for model conditioning
POINTCLOUD_SCHEMA = _schema(
    "pointcloud",
    [
        pa.field("hairstyle_id", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("points", pa.list_(pa.float32()), nullable=False),  # (10000, 3) flattened
        pa.field("normals", pa.list_(pa.float32()), nullable=False),  # (10000, 3) flattened
    ],
)


class SchemaError(ValueError):
    """A table or file does not match the schema it is read as."""


def validate(table_schema: pa.Schema, schema: pa.Schema, *, where: str = "table") -> None:
    """Check that ``table_schema`` has every field of ``schema`` with the same type.

    Parameters
    ----------
    table_schema : pyarrow.Schema
        The schema found (of a table or a Parquet file).
    schema : pyarrow.Schema
        The schema expected.
    where : str
        Name of the file or table, for the message.

    Raises
    ------
    SchemaError
        Naming ``where`` and the first field that is missing or of another type.
    """
    name = (schema.metadata or {}).get(META_SCHEMA_NAME, b"?").decode()
    for field in schema:
        idx = table_schema.get_field_index(field.name)
        if idx < 0:
            raise SchemaError(f"{where}: not a {name} table: field {field.name!r} is missing")
        found = table_schema.field(idx).type
        if found != field.type:
            raise SchemaError(
                f"{where}: field {field.name!r} is {found}, expected {field.type} ({name} schema)"
            )
    found_version = (table_schema.metadata or {}).get(META_SCHEMA_VERSION)
    if found_version is not None and found_version.decode() != SCHEMA_VERSION:
        raise SchemaError(
            f"{where}: schema version {found_version.decode()}, this code reads {SCHEMA_VERSION}"
        )


def open_parquet(path: str | Path, schema: pa.Schema) -> pq.ParquetFile:
    """Open a Parquet file for streaming as ``schema``; unreadable or foreign files raise
    SchemaError naming the file (and the field)."""
    path = Path(path)
    try:
        pf = pq.ParquetFile(path)
    except (OSError, pa.ArrowException) as exc:
        raise SchemaError(f"{path}: not a readable Parquet file ({exc})") from exc
    validate(pf.schema_arrow, schema, where=str(path))
    return pf


def read_row_group(
    pf: pq.ParquetFile,
    index: int,
    schema: pa.Schema,
    *,
    where: str,
    columns: list[str] | None = None,
) -> pa.Table:
    """One row group, with corrupt data reported as SchemaError naming ``where``."""
    try:
        return pf.read_row_group(index, columns=columns or schema.names)
    except (OSError, pa.ArrowException) as exc:
        raise SchemaError(f"{where}: truncated or corrupt Parquet data ({exc})") from exc


def read_table(path: str | Path, schema: pa.Schema) -> pa.Table:
    """Read one Parquet file as ``schema``; unreadable or foreign files raise SchemaError."""
    pf = open_parquet(path, schema)
    try:
        table = pf.read(columns=schema.names)
    except (OSError, pa.ArrowException) as exc:
        raise SchemaError(f"{path}: truncated or corrupt Parquet data ({exc})") from exc
    return table.cast(schema)
