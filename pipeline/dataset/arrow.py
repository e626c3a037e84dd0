"""Arrow arrays from Python values and numpy, and numpy views of Arrow arrays, without
pandas.

``pa.array`` and ``Array.to_numpy`` import pandas on their first call in a process, to ask
whether their input is a pandas object: 0.3-0.4 s on this machine kind, in every stage
process and every Dask worker, for a package nothing here uses. The same arrays are
built here from their buffers (``pa.Array.from_buffers``), and read back as numpy views
of those buffers. The types are the ones the schemas use: fixed-width numbers, booleans,
strings, and lists of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa


def _validity(values: Sequence) -> tuple[pa.Buffer | None, int]:
    """The validity bitmap of ``values`` (None is null) and its null count; no bitmap
    when nothing is null, as ``pa.array`` builds it."""
    valid = np.fromiter((v is not None for v in values), dtype=bool, count=len(values))
    nulls = len(values) - int(valid.sum())
    if nulls == 0:
        return None, 0
    return pa.py_buffer(np.packbits(valid, bitorder="little")), nulls


def array(values: Sequence | np.ndarray, type: pa.DataType) -> pa.Array:
    """``pa.array(values, type)`` for these types, None in a sequence as null.

    Parameters
    ----------
    values : a sequence of Python scalars (or of sequences, for a list type), or a
        numpy array of a fixed-width type
    type : a fixed-width number or boolean, a string, or a list of one of these
    """
    if pa.types.is_list(type):
        return _list_array(values, type)
    if pa.types.is_string(type):
        validity, nulls = _validity(values)
        encoded = [b"" if v is None else v.encode() for v in values]
        offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
        np.cumsum([len(e) for e in encoded], out=offsets[1:])
        return pa.Array.from_buffers(
            type,
            len(encoded),
            [validity, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
            null_count=nulls,
        )
    if isinstance(values, np.ndarray):
        validity, nulls = None, 0
        data = values.ravel()
    else:
        validity, nulls = _validity(values)
        zero = False if pa.types.is_boolean(type) else 0
        data = [zero if v is None else v for v in values]
    if pa.types.is_boolean(type):
        bits = np.packbits(np.asarray(data, dtype=bool), bitorder="little")
        return pa.Array.from_buffers(
            type, len(data), [validity, pa.py_buffer(bits)], null_count=nulls
        )
    dtype = np.dtype(type.to_pandas_dtype())
    given = np.asarray(data)
    typed = np.ascontiguousarray(given, dtype=dtype)
    if dtype.kind in "iu" and given.dtype != dtype and not np.array_equal(typed, given):
        raise ValueError(f"values that {type} cannot hold exactly")  # pa.array's safe cast
    return pa.Array.from_buffers(
        type, len(typed), [validity, pa.py_buffer(typed)], null_count=nulls
    )


def _list_array(values: Sequence, type: pa.ListType) -> pa.ListArray:
    """One list per row of ``values``: a sequence, or a numpy array (flattened); None is a
    null list. The values of all rows go in one concatenation (numpy) or one list."""
    validity, nulls = _validity(values)
    rows = [() if v is None else v for v in values]
    lengths = [v.size if isinstance(v, np.ndarray) else len(v) for v in rows]
    offsets = np.zeros(len(rows) + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    value_type = type.value_type
    if pa.types.is_string(value_type):
        flat = [x for v in rows for x in v]
    else:
        dtype = bool if pa.types.is_boolean(value_type) else value_type.to_pandas_dtype()
        parts = [np.asarray(v).ravel() for v in rows]
        flat = np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
    child = array(flat, value_type)
    return pa.ListArray.from_buffers(
        type, len(rows), [validity, pa.py_buffer(offsets)], null_count=nulls, children=[child]
    )


def to_numpy(arr: pa.Array) -> np.ndarray:
    """The values of a fixed-width or boolean array with no nulls as numpy (a view of the
    Arrow buffer where the type allows), as ``arr.to_numpy(zero_copy_only=False)``."""
    if arr.null_count:
        raise ValueError(f"{arr.type} array with {arr.null_count} nulls: no numpy view")
    data = arr.buffers()[1]
    if data is None:  # an empty array may have no data buffer
        return np.zeros(
            0, dtype=bool if pa.types.is_boolean(arr.type) else arr.type.to_pandas_dtype()
        )
    if pa.types.is_boolean(arr.type):
        bits = np.frombuffer(data, dtype=np.uint8)
        return np.unpackbits(bits, bitorder="little")[arr.offset : arr.offset + len(arr)].view(bool)
    dtype = np.dtype(arr.type.to_pandas_dtype())
    return np.frombuffer(data, dtype=dtype, count=arr.offset + len(arr))[arr.offset :]


def list_offsets(arr: pa.ListArray) -> np.ndarray:
    """(n + 1,) int32: row i's values are ``arr.values[offsets[i]:offsets[i + 1]]``."""
    return to_numpy(arr.offsets)
