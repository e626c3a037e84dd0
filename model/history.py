"""A training run's curve: ``history.jsonl`` in its folder, a line per step as it ends."""

from __future__ import annotations

import json
from pathlib import Path

HISTORY_FILE = "history.jsonl"


def read_history(out: str | Path) -> list[dict]:
    """The rows a run in ``out`` has logged, one per step (also while it runs)."""
    path = Path(out) / HISTORY_FILE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class History:
    """``out/history.jsonl``, a line per step as it ends (a run cut short keeps its curve);
    a resumed run keeps the rows up to its checkpoint and goes on from there."""

    def __init__(self, out: Path, start: int):
        out.mkdir(parents=True, exist_ok=True)
        self.path = out / HISTORY_FILE
        kept = [r for r in read_history(out) if r["step"] <= start] if start else []
        self.rows: list[dict] = []
        self.fh = self.path.open("w")
        for r in kept:
            self.fh.write(json.dumps(r) + "\n")
        self.fh.flush()

    def add(self, row: dict) -> None:
        self.rows.append(row)
        self.fh.write(json.dumps(row) + "\n")
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()
