"""`params.yaml`: one frozen dataclass per section, one source per number."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

DEFAULT_PARAMS = Path("params.yaml")


@dataclass(frozen=True)
class InputParams:
    #: folder of .vrm/.glb/.gltf files; the default is the synthesized corpus
    dir: str = "data/corpus"


@dataclass(frozen=True)
class SynthesizeParams:
    out: str = "data/corpus"
    n: int = 200
    seed: int = 1
    #: share of characters written as VRM 0.x (facing -z) instead of VRM 1.0
    share_vrm0: float = 0.3
    #: share of characters whose hair mesh is skinned (node transform ignored)
    share_skinned: float = 0.5
    #: shares of labelled defects (the rest are clean characters)
    share_minor_defects: float = 0.08
    share_low_recall: float = 0.05
    share_outlier: float = 0.03
    share_too_many_points: float = 0.02
    share_truncated: float = 0.01
    share_random_bytes: float = 0.01
    share_no_hair: float = 0.01
    share_nan: float = 0.01
    share_duplicate: float = 0.02


@dataclass(frozen=True)
class ExtractParams:
    out: str = "data/extract"
    #: case-insensitive regex a material or node name must match
    include: str = "hair"
    #: case-insensitive regex that excludes a primitive (the scalp cap)
    exclude: str = "hairback"
    max_vertices: int = 5_000_000
    #: input files per partition (one output part each)
    partition_size: int = 32


@dataclass(frozen=True)
class MergeParams:
    out: str = "data/merge"
    #: merge distance in normalized units
    tolerance: float = 1e-6
    #: faces of smaller area (normalized units^2) are degenerate
    min_face_area: float = 1e-14


@dataclass(frozen=True)
class SplitParams:
    out: str = "data/split"


@dataclass(frozen=True)
class UnitsParams:
    out: str = "data/units"
    min_rings: int = 3


@dataclass(frozen=True)
class GatesParams:
    out: str = "data/gates"
    min_recall: float = 0.98
    max_width_thickness: float = 0.10
    max_points: int = 6000


@dataclass(frozen=True)
class StandardizeParams:
    out: str = "data/standardize"


@dataclass(frozen=True)
class ParameterizeParams:
    out: str = "data/parameterize"
    #: percentile of per-card max y that places the root anchor
    anchor_percentile: float = 95.0


@dataclass(frozen=True)
class ShardsParams:
    out: str = "data/shards"
    hairstyles_per_shard: int = 1024
    row_group_size: int = 64
    #: hairstyles in the test and validation splits (the paper's test split has 100)
    test_size: int = 10
    val_size: int = 10
    #: grid of the geometry hash used for duplicates and splits (normalized units)
    hash_quantum: float = 1e-4


@dataclass(frozen=True)
class PointcloudsParams:
    out: str = "data/pointclouds"
    n_points: int = 10_000
    seed: int = 0


@dataclass(frozen=True)
class StatsParams:
    out: str = "data/stats"


@dataclass(frozen=True)
class TrainParams:
    out: str = "data/model"
    #: model preset (tiny, paper) or a YAML/JSON config file
    config: str = "tiny"
    max_steps: int = 120
    #: DVCLive folder (metrics and loss curves for `dvc plots show`)
    live: str = "dvclive"


@dataclass(frozen=True)
class EvaluateParams:
    out: str = "data/evaluate"
    max_hairstyles: int = 3
    max_tokens: int = 2500
    temperature: float = 0.0
    seed: int = 0


@dataclass(frozen=True)
class ExecutionParams:
    #: address of an existing Dask scheduler; null: a LocalCluster (or DASK_SCHEDULER_ADDRESS)
    scheduler: str | None = None
    #: LocalCluster worker processes; 0 = one per core; -1 = run in this process
    workers: int = 0


@dataclass(frozen=True)
class Params:
    input: InputParams = field(default_factory=InputParams)
    synthesize: SynthesizeParams = field(default_factory=SynthesizeParams)
    extract: ExtractParams = field(default_factory=ExtractParams)
    merge: MergeParams = field(default_factory=MergeParams)
    split: SplitParams = field(default_factory=SplitParams)
    units: UnitsParams = field(default_factory=UnitsParams)
    gates: GatesParams = field(default_factory=GatesParams)
    standardize: StandardizeParams = field(default_factory=StandardizeParams)
    parameterize: ParameterizeParams = field(default_factory=ParameterizeParams)
    shards: ShardsParams = field(default_factory=ShardsParams)
    pointclouds: PointcloudsParams = field(default_factory=PointcloudsParams)
    stats: StatsParams = field(default_factory=StatsParams)
    train: TrainParams = field(default_factory=TrainParams)
    evaluate: EvaluateParams = field(default_factory=EvaluateParams)
    execution: ExecutionParams = field(default_factory=ExecutionParams)

    def replace(self, **sections: dict) -> Params:
        """A copy with keys of some sections changed: ``p.replace(gates={"max_points": 10})``."""
        changes = {
            name: dataclasses.replace(getattr(self, name), **values)
            for name, values in sections.items()
        }
        return dataclasses.replace(self, **changes)

    def hash(self, *sections: str) -> str:
        """sha256 of the named sections (all that shape the data when none are named)."""
        names = sections or DATA_SECTIONS
        blob = {
            name: {k: v for k, v in dataclasses.asdict(getattr(self, name)).items() if k != "out"}
            for name in names
        }
        return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


#: sections whose values change the shards
DATA_SECTIONS = (
    "extract",
    "merge",
    "split",
    "units",
    "gates",
    "standardize",
    "parameterize",
    "shards",
)


def _section(cls, values: dict | None):
    values = values or {}
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"unknown params for {cls.__name__}: {sorted(unknown)}")
    return cls(**values)


def load_params(path: str | Path = DEFAULT_PARAMS) -> Params:
    """Read ``params.yaml``; missing sections and keys take the defaults above."""
    path = Path(path)
    raw = yaml.safe_load(path.read_text()) if path.exists() else {}
    raw = raw or {}
    kwargs = {}
    for f in dataclasses.fields(Params):
        kwargs[f.name] = _section(f.default_factory, raw.get(f.name))  # type: ignore[misc]
    unknown = set(raw) - set(kwargs)
    if unknown:
        raise ValueError(f"{path}: unknown sections {sorted(unknown)}")
    return Params(**kwargs)
