"""Exact duplicates found before the work: a claim per (geometry key, source) on disk.

A file whose key (the hash of its hair geometry after extract) was already claimed by a
file that sorts before it skips the rest of its chain. The claims live in a folder beside
the parts the tasks write, so every worker of a run sees them, in this process or on a
Dask cluster, and each claim is one small file (no lock, no server):

    claims/KEY/SOURCE_SHA1.json     {"source": ..., "row": ..., "went_on": ...}

Timing decides only how much work is saved, never the result. The first file by source
of every key never sees an earlier claim and always goes on; a later one goes on when it
claims before the earlier one does (both workers busy at once), and :meth:`Claims.resolve`
then takes it out again. After the run every later file of a key is one ``duplicate``
report row, whichever way it went.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import xxhash

from pipeline.dataset.records import Rejected, rejected_row
from schemas import Reason

#: claims of files whose chain went on: a later claimant that went on is taken out of its
#: task's output part after the run
WENT_ON = "went_on"


def geometry_key(*arrays: np.ndarray) -> str:
    """A 128-bit hash of the arrays' dtypes, shapes and bytes: equal exactly when the
    geometry is.

    XXH3-128, not sha256, for speed: it runs on every file. Two different geometries
    share a key by chance with a probability of 2^-128 per pair; a key is not a defence
    against a file made to collide with another (that file could only make the later of
    the two a duplicate).
    The file's own identity stays its sha256 (``Identity.source_sha256``).
    """
    digest = xxhash.xxh3_128()
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(f"{a.dtype.str}{a.shape}".encode())
        digest.update(a.data)  # the buffer itself: no copy of its bytes
    return digest.hexdigest()


class Claims:
    """The claims of one run under ``root``; ``out``: the part the claimant's records go
    to (one task's), for claiming."""

    def __init__(self, root: str | Path, out: str | None = None):
        self.root = Path(root)
        self.out = out

    def _path(self, key: str, source: str) -> Path:
        name = hashlib.sha1(source.encode(), usedforsecurity=False).hexdigest()
        return self.root / key / f"{name}.json"

    def claim(self, key: str, rejected: Rejected) -> bool:
        """Claim ``key`` for ``rejected.ident.source``; whether its chain goes on (no file
        that sorts before it has claimed the key). ``rejected`` is its report row should it
        be a duplicate."""
        source = rejected.ident.source
        path = self._path(key, source)
        path.parent.mkdir(exist_ok=True)  # not the run's folders, gone once it ended
        record = {"source": source, "row": rejected_row(rejected), WENT_ON: self.out}
        _write(path, record)
        # only the others' claims are read back (the usual key has none)
        if any(c["source"] < source for c in self._read(path.parent, skip=path.name)):
            _write(path, {**record, WENT_ON: None})
            return False
        return True

    @staticmethod
    def _read(folder: Path, skip: str | None = None) -> list[dict]:
        """The claims in ``folder`` (by file name), but the one named ``skip``."""
        names = sorted(n for n in os.listdir(folder) if n.endswith(".json") and n != skip)
        return [json.loads((folder / n).read_text()) for n in names]

    def resolve(self) -> tuple[list[dict], dict[str, set[str]]]:
        """After the run: the ``duplicate`` report row of every later claimant, and, by
        output part, the sources that went on although an earlier file has their key."""
        rows, late = [], {}
        if not self.root.exists():
            return rows, late
        for folder in sorted(self.root.iterdir()):
            claims = sorted(self._read(folder), key=lambda c: c["source"])
            first = claims[0]
            for c in claims[1:]:
                message = (
                    f"same geometry as {first['source']} ({first['row']['hairstyle_id']}): "
                    "exact, after extract"
                )
                rows.append({**c["row"], "reason": Reason.DUPLICATE, "message": message})
                if c[WENT_ON]:
                    late.setdefault(c[WENT_ON], set()).add(c["source"])
        return rows, late

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def _write(path: Path, record: dict) -> None:
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record))
    tmp.replace(path)
