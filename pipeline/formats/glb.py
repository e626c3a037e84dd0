"""A minimal GLB writer: accessors packed into one binary buffer, JSON from the caller."""

from __future__ import annotations

import json
import struct

import numpy as np

from pipeline.formats.gltf import CHUNK_BIN, CHUNK_JSON, COMPONENT_DTYPES, GLB_MAGIC


class GlbWriter:
    """Builds a GLB: accessors into one binary buffer, JSON assembled by the caller."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._offset = 0
        self.buffer_views: list[dict] = []
        self.accessors: list[dict] = []

    def add_view(self, raw: bytes, *, target: int | None = None) -> int:
        pad = -self._offset % 4
        if pad:
            self._chunks.append(b"\x00" * pad)
            self._offset += pad
        view = {"buffer": 0, "byteOffset": self._offset, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self._chunks.append(raw)
        self._offset += len(raw)
        self.buffer_views.append(view)
        return len(self.buffer_views) - 1

    def add_accessor(self, array: np.ndarray, atype: str, *, target: int | None = None) -> int:
        array = np.ascontiguousarray(array)
        ctype = {np.dtype(v): k for k, v in COMPONENT_DTYPES.items()}[array.dtype]
        view = self.add_view(array.astype(array.dtype.newbyteorder("<")).tobytes(), target=target)
        acc = {
            "bufferView": view,
            "componentType": ctype,
            "count": int(array.shape[0]),
            "type": atype,
        }
        if atype == "VEC3" and array.dtype == np.float32 and len(array):
            acc["min"] = [float(v) for v in np.nanmin(array, axis=0)]
            acc["max"] = [float(v) for v in np.nanmax(array, axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def finish(self, doc: dict) -> bytes:
        binary = b"".join(self._chunks)
        binary += b"\x00" * (-len(binary) % 4)
        doc = dict(doc)
        doc["buffers"] = [{"byteLength": len(binary)}]
        doc["bufferViews"] = self.buffer_views
        doc["accessors"] = self.accessors
        js = json.dumps(doc, separators=(",", ":"), sort_keys=True).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        return b"".join(
            [
                struct.pack("<4sII", GLB_MAGIC, 2, total),
                struct.pack("<II", len(js), CHUNK_JSON),
                js,
                struct.pack("<II", len(binary), CHUNK_BIN),
                binary,
            ]
        )
