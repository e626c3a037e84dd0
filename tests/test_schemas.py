"""Schemas: a wrong, foreign or truncated file fails with its name and the field."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import schemas
from pipeline.run.io import write_report


def test_every_reason_and_cause_is_listed():
    assert {r.value for r in schemas.Reason} == {
        "unreadable",
        "no_hair",
        "invalid_geometry",
        "low_recall",
        "outlier_width_thickness",
        "too_many_points",
        "duplicate",
        "worker_crashed",
        "license",
    }
    names = set(schemas.REPORT_SCHEMA.names)
    assert {f"n_cards_{c.value}" for c in schemas.CardCause} <= names


def test_missing_field_is_named(tmp_path):
    path = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"source": ["a"], "other": [1]}), path)
    with pytest.raises(schemas.SchemaError, match=r"foreign\.parquet.*'hairstyle_id'"):
        schemas.read_table(path, schemas.REPORT_SCHEMA)


def test_wrong_type_is_named(tmp_path):
    path = tmp_path / "typed.parquet"
    fields = {f.name: pa.array([None], f.type) for f in schemas.REPORT_SCHEMA}
    fields["recall"] = pa.array(["high"])
    pq.write_table(pa.table(fields), path)
    with pytest.raises(schemas.SchemaError, match=r"typed\.parquet.*'recall'"):
        schemas.read_table(path, schemas.REPORT_SCHEMA)


def test_truncated_file_is_named(tmp_path):
    write_report([], tmp_path)
    path = tmp_path / "report.parquet"
    path.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(schemas.SchemaError, match=r"report\.parquet"):
        schemas.read_table(path, schemas.REPORT_SCHEMA)


def test_schema_version_mismatch(tmp_path):
    path = tmp_path / "old.parquet"
    table = pa.Table.from_pylist([], schema=schemas.REPORT_SCHEMA)
    table = table.replace_schema_metadata({schemas.META_SCHEMA_VERSION: b"0.1"})
    pq.write_table(table, path)
    with pytest.raises(schemas.SchemaError, match="version 0.1"):
        schemas.read_table(path, schemas.REPORT_SCHEMA)
