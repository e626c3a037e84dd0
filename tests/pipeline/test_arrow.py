"""Arrow arrays without pandas: the same arrays as ``pa.array`` / ``to_numpy`` (the oracle),
and a build that never imports pandas."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from pipeline.dataset import arrow

CASES = [
    ([1, 2, None, -4], pa.int64()),
    ([7, 0, 3], pa.int32()),
    ([1, -2], pa.int8()),
    ([], pa.int32()),
    ([0.5, None, -0.0, 3], pa.float64()),
    ([0.1, 2.5e-8], pa.float32()),
    ([True, False, None, True, True, False, False, True, True], pa.bool_()),
    (["a", "", None, "héllo", "毛"], pa.string()),
    ([], pa.string()),
    ([None, None], pa.string()),
    ([["a", "bc"], [], None, ["é"]], pa.list_(pa.string())),
    ([[True, False], [True] * 11, []], pa.list_(pa.bool_())),
    ([[1.5, 2.0], [], [3.25]], pa.list_(pa.float32())),
]


@pytest.mark.parametrize(("values", "type_"), CASES)
def test_arrays_equal_pyarrows_own(values, type_):
    ours = arrow.array(values, type_)
    ours.validate(full=True)
    theirs = pa.array(values, type_)
    assert ours.type == theirs.type
    assert ours.null_count == theirs.null_count
    assert ours.equals(theirs)
    assert ours.to_pylist() == theirs.to_pylist()


def test_nan_and_signed_zero_keep_their_bits():
    values = np.array([np.nan, -0.0, 0.0, np.inf])
    back = arrow.to_numpy(arrow.array(values, pa.float64()))
    assert back.tobytes() == values.tobytes()


@pytest.mark.parametrize(
    "values", [np.arange(5, dtype=np.int32), np.linspace(0, 1, 7), np.zeros(0, np.float32)]
)
def test_numpy_arrays_and_views_round_trip(values):
    type_ = pa.from_numpy_dtype(values.dtype)
    arr = arrow.array(values, type_)
    assert arr.equals(pa.array(values, type_))
    np.testing.assert_array_equal(arrow.to_numpy(arr), values)
    # a slice's view starts at its offset, as to_numpy's does
    if len(values) > 2:
        np.testing.assert_array_equal(arrow.to_numpy(arr.slice(1, 2)), values[1:3])


def test_list_offsets_and_values_of_a_sliced_list_column():
    lists = pa.array([[1.0, 2.0], [3.0], [], [4.0, 5.0, 6.0]], pa.list_(pa.float64()))
    part = lists.slice(1, 3)
    offsets = arrow.list_offsets(part)
    np.testing.assert_array_equal(offsets, part.offsets.to_numpy())
    values = arrow.to_numpy(part.values)
    assert [list(values[offsets[i] : offsets[i + 1]]) for i in range(3)] == part.to_pylist()
    bools = pa.array([True, False, True, True, False, True, False, False, True, True])
    np.testing.assert_array_equal(
        arrow.to_numpy(bools.slice(3, 6)), bools.slice(3, 6).to_numpy(zero_copy_only=False)
    )


def test_values_a_type_cannot_hold_are_refused():
    with pytest.raises(ValueError):
        arrow.array([2**40], pa.int32())
    with pytest.raises(ValueError):
        arrow.array([1.5], pa.int64())
    with pytest.raises(ValueError):
        arrow.to_numpy(pa.array([1.0, None]))


REPO = Path(__file__).resolve().parents[2]
REAL_VITA = REPO.parent / "shared" / "real-vroid" / "hair_Vita.vrm"


def test_a_build_never_imports_pandas(tmp_path):
    """pyarrow's pa.array and to_numpy import pandas (0.3-0.4 s) on their first call in a
    process: an in-process build, its report and its card, must not call them."""
    if not REAL_VITA.exists():
        pytest.skip("../shared is absent (a user's clone)")
    (tmp_path / "in").mkdir()
    shutil.copy(REAL_VITA, tmp_path / "in" / REAL_VITA.name)
    code = (
        "import json, sys\n"
        "from animehair.cli import main\n"
        "sys.argv = ['animehair', 'build', sys.argv[1], '--out', sys.argv[2], '--workers', '-1']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(json.dumps('pandas' in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "in"), str(tmp_path / "out")],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False
    assert len(list((tmp_path / "out").rglob("*.parquet"))) >= 2  # shards and clouds
