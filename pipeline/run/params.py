"""`params.yaml`: one frozen dataclass per section, one source per number.

The project's ``params.yaml`` is the only place a default value is written: the
dataclasses below declare each key's type and meaning, :func:`default_params` reads the
values. A user's params file (``--params``, or ``./params.yaml`` where DVC runs) may name
any subset of sections and keys; the rest keep the project's values.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import typing
from dataclasses import dataclass
from pathlib import Path

import yaml

from pipeline.run.errors import UserError, nearest

#: the params file a command reads unless told otherwise (DVC runs in the project root)
DEFAULT_PARAMS = Path("params.yaml")
#: the project's own params file: every default lives there
PROJECT_PARAMS = Path(__file__).resolve().parents[2] / "params.yaml"
#: keys that name where an artifact goes, not what it holds (outside the params hash)
PATH_KEYS = ("out", "metrics", "live", "clock")
#: libyaml's parser under PyYAML's safe constructors where PyYAML was built with it: the
#: same values, several times faster, and every command reads params twice (the
#: project's file, then the user's)
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


@dataclass(frozen=True)
class InputParams:
    #: folder of .vrm/.glb/.gltf files; the default is the synthesized corpus
    dir: str


@dataclass(frozen=True)
class SynthesizeParams:
    out: str
    n: int
    seed: int
    #: share of characters written as VRM 0.x (facing -z) instead of VRM 1.0
    share_vrm0: float
    #: share of characters whose hair mesh is skinned (node transform ignored)
    share_skinned: float
    #: shares of labelled defects (the rest are clean characters)
    share_minor_defects: float
    share_low_recall: float
    share_outlier: float
    share_too_many_points: float
    share_truncated: float
    share_random_bytes: float
    share_no_hair: float
    share_nan: float
    share_duplicate: float
    #: the style mix (stages/synthesize/styles.py): relative weights, normalized
    style_long_straight: float
    style_bob: float
    style_short_spiky: float
    style_ponytail: float
    style_twin_tails: float
    style_side_buns: float
    style_wavy_long: float
    style_hime: float
    style_fringe: float
    style_short_straight: float
    #: shares of the bang variants; the rest are straight
    bangs_swept: float
    bangs_parted: float
    bangs_asymmetric: float
    #: the grammar's scales (1: as designed): the head's radius, hair length below the
    #: hair line, curl and wave, cards per group, card width, ring spacing (fewer points
    #: per card above 1) and how far down the crown the roots start
    head_scale: float
    length_scale: float
    curl_scale: float
    cards_scale: float
    width_scale: float
    spacing_scale: float
    crown_scale: float


@dataclass(frozen=True)
class ExtractParams:
    out: str
    #: case-insensitive regex a material or node name must match
    include: str
    #: case-insensitive regex that excludes a primitive (the scalp cap)
    exclude: str
    #: hair vertices of one file at most (real VRoid hair: 5K-50K); with the face cap,
    #: what bounds every later stage's memory
    max_vertices: int
    #: hair triangles of one file at most
    max_faces: int
    #: bytes of one input file at most (it is read whole)
    max_file_bytes: int
    #: bytes of the glTF JSON at most (parsed into Python objects)
    max_json_bytes: int
    #: scene nodes and mesh primitives at most (each costs a Python step)
    max_nodes: int
    max_primitives: int
    #: input files per partition (one output part each)
    partition_size: int
    #: hair-only files (no body, no skeleton) are placed by their metres: the largest
    #: extent of the character they stand for (metres) ...
    hair_only_extent: float
    #: ... and the normalized z of their hair's top centre (x is 0, y the top, 0.5)
    hair_only_top_z: float


@dataclass(frozen=True)
class LicenseParams:
    #: permissions a file's terms must grant, of redistribution, modification, commercial
    #: (anything not stated fails); empty: the gate only records the terms
    require: tuple[str, ...]

    def __post_init__(self):
        known = ("redistribution", "modification", "commercial")
        object.__setattr__(self, "require", tuple(self.require))
        unknown = set(self.require) - set(known)
        if unknown:
            raise ValueError(f"license.require: unknown permissions {sorted(unknown)} ({known})")


@dataclass(frozen=True)
class MergeParams:
    out: str
    #: open seams whose two sides lie this close are stitched (the file's units: metres
    #: in glTF); exact copies are welded at any value
    seam_tolerance: float
    #: distinct vertices allowed within one tolerance cell; more is a pile, rejected
    max_cell_vertices: int


@dataclass(frozen=True)
class SplitParams:
    out: str


@dataclass(frozen=True)
class UnitsParams:
    out: str
    min_rings: int


@dataclass(frozen=True)
class GatesParams:
    out: str
    min_recall: float
    max_width_thickness: float
    max_points: int


@dataclass(frozen=True)
class StandardizeParams:
    out: str


@dataclass(frozen=True)
class ParameterizeParams:
    out: str
    #: percentile of per-card max y that places the root anchor
    anchor_percentile: float


@dataclass(frozen=True)
class ShardsParams:
    out: str
    #: DVC metrics file of the shard counts
    metrics: str
    hairstyles_per_shard: int
    row_group_size: int
    #: hairstyles in the test and validation splits (the paper's test split has 100)
    test_size: int
    val_size: int
    #: grid of the geometry hash used for duplicates and splits (normalized units)
    hash_quantum: float
    #: an official ``train_list.json``: files whose path holds a listed id go to train
    train_list: str | None


@dataclass(frozen=True)
class PointcloudsParams:
    out: str
    n_points: int
    seed: int


@dataclass(frozen=True)
class StatsParams:
    out: str
    #: DVC metrics file of the statistics
    metrics: str


@dataclass(frozen=True)
class ReportParams:
    #: folder of the HTML report (index.html, thumbs/, histograms.png)
    out: str


@dataclass(frozen=True)
class TrainParams:
    out: str
    #: model preset (tiny, small, paper) or a YAML/JSON config file
    config: str
    #: optimizer steps; null: the preset's own
    max_steps: int | None
    #: DVCLive folder (metrics and loss curves for `dvc plots show`)
    live: str
    #: the run's seconds and tokens/s, outside every DVC output (they change run to run)
    clock: str


@dataclass(frozen=True)
class EvaluateParams:
    out: str
    #: DVC metrics file of the evaluation
    metrics: str
    max_hairstyles: int
    max_tokens: int
    temperature: float
    seed: int
    #: the evaluation's seconds per hairstyle, outside every DVC output
    clock: str


@dataclass(frozen=True)
class ExecutionParams:
    #: address of an existing Dask scheduler; null: a LocalCluster (or DASK_SCHEDULER_ADDRESS)
    scheduler: str | None
    #: LocalCluster worker processes; 0 = one per core; -1 = run in this process
    workers: int
    #: memory of each LocalCluster worker: past 95% of it the worker is killed and the
    #: file it held reported as worker_crashed
    memory_limit: str


@dataclass(frozen=True)
class Params:
    input: InputParams
    synthesize: SynthesizeParams
    extract: ExtractParams
    license: LicenseParams
    merge: MergeParams
    split: SplitParams
    units: UnitsParams
    gates: GatesParams
    standardize: StandardizeParams
    parameterize: ParameterizeParams
    shards: ShardsParams
    pointclouds: PointcloudsParams
    stats: StatsParams
    report: ReportParams
    train: TrainParams
    evaluate: EvaluateParams
    execution: ExecutionParams

    def replace(self, **sections: dict) -> Params:
        """A copy with keys of some sections changed: ``p.replace(gates={"max_points": 10})``."""
        changes = {
            name: dataclasses.replace(getattr(self, name), **values)
            for name, values in sections.items()
        }
        return dataclasses.replace(self, **changes)

    def hash(self, *sections: str) -> str:
        """sha256 of the named sections (all that shape the data when none are named);
        the artifact paths (``PATH_KEYS``) do not count."""
        names = sections or DATA_SECTIONS
        blob = {
            name: {
                k: v
                for k, v in dataclasses.asdict(getattr(self, name)).items()
                if k not in PATH_KEYS
            }
            for name in names
        }
        return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


#: sections whose values change the shards
DATA_SECTIONS = (
    "extract",
    "license",
    "merge",
    "split",
    "units",
    "gates",
    "standardize",
    "parameterize",
    "shards",
)


def _read(path: Path) -> dict:
    try:
        raw = yaml.load(path.read_text(), Loader=YAML_LOADER) if path.exists() else None
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if raw is not None and not isinstance(raw, dict):
        raise UserError(f"{path}: a params file is a mapping of sections")
    return raw or {}


def _section(cls, name: str, defaults: dict, values: dict | None, where: Path):
    values = values or {}
    if not isinstance(values, dict):
        raise UserError(f"{where}: section {name} is a mapping of params, not {values!r}")
    known = [f.name for f in dataclasses.fields(cls)]
    for key in values:
        if key not in known:
            raise UserError(
                f"{where}: {name} has no param {key!r}{nearest(str(key), known)}; "
                f"its params: {', '.join(known)}"
            )
    merged = {**defaults, **values}
    missing = set(known) - set(merged)
    if missing:
        raise ValueError(f"{PROJECT_PARAMS}: section {name} lacks {sorted(missing)}")
    hints = typing.get_type_hints(cls)
    for key in known:
        _check(f"{where}: {name}.{key}", key, merged[key], hints[key])
    try:
        return cls(**merged)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: {name}: {exc}") from None


#: ranges by key name: a share lies in [0, 1], a weight is not negative, a tolerance or
#: a grid step is positive
_RANGES = (
    (lambda k: k.startswith(("share_", "bangs_")), lambda v: 0 <= v <= 1, "a share in [0, 1]"),
    (lambda k: k.startswith("style_"), lambda v: v >= 0, "a weight >= 0"),
    (lambda k: k.endswith("_scale"), lambda v: 0 < v <= 10, "a scale in (0, 10]"),
    (lambda k: k.endswith(("tolerance", "quantum")), lambda v: v > 0, "a positive number"),
)
_KINDS = {float: "a number", int: "a whole number", str: "a string", bool: "true or false"}


def _check(where: str, key: str, value, hint) -> None:
    """A :class:`UserError` unless ``value`` is of the type ``hint`` and in its range."""
    args = typing.get_args(hint)
    if type(None) in args:  # X | None
        if value is None:
            return
        hint = next(a for a in args if a is not type(None))
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise UserError(f"{where} must be a list of strings, got {value!r}")
        return
    ok = {
        float: lambda v: isinstance(v, int | float) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        str: lambda v: isinstance(v, str),
        bool: lambda v: isinstance(v, bool),
    }[hint]
    if not ok(value):
        raise UserError(f"{where} must be {_KINDS[hint]}, got {value!r}")
    for applies, inside, what in _RANGES:
        if hint in (int, float) and applies(key) and not inside(value):
            raise UserError(f"{where} must be {what}, got {value!r}")


def load_params(path: str | Path = DEFAULT_PARAMS) -> Params:
    """Read a params file over the project's defaults (:data:`PROJECT_PARAMS`); a bad
    key, type or range is a :class:`UserError` naming it."""
    path = Path(path)
    if path != DEFAULT_PARAMS and not path.is_file():
        raise UserError(f"params file {path} does not exist")
    base = _read(PROJECT_PARAMS)
    raw = _read(path)
    kwargs = {
        name: _section(cls, name, base.get(name, {}), raw.get(name), path)
        for name, cls in typing.get_type_hints(Params).items()
    }
    unknown = sorted(set(raw) - set(kwargs))
    if unknown:
        raise UserError(
            f"{path}: no section {unknown[0]!r}{nearest(str(unknown[0]), kwargs)}; "
            f"sections: {', '.join(kwargs)}"
        )
    return Params(**kwargs)


@functools.cache
def default_params() -> Params:
    """The project's params (``params.yaml`` at the project root)."""
    return load_params(PROJECT_PARAMS)
