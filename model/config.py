"""Model and training configurations (frozen dataclasses; named presets).

The presets are the one place a model or training number is written: every field a
preset sets has no default here. A YAML/JSON config file names the preset it starts
from (``preset: cpu_small``) and overrides keys below it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from model.charm_config import CharmConfig, ShapeVAEConfig
from model.tokenizer import TokenizerConfig
from pipeline.run.errors import UserError, nearest

#: the keys of a row or summary that read the clock: the same run gives other values each time
CLOCK_KEYS = ("seconds", "tokens_per_s", "seconds_per_hairstyle")


def without_clock(row: dict) -> dict:
    """``row`` less the clock's keys (:data:`CLOCK_KEYS`)."""
    return {k: v for k, v in row.items() if k not in CLOCK_KEYS}


@dataclass(frozen=True)
class ConditionConfig:
    """Perceiver-style point-cloud encoder (Michelangelo-like, trained from scratch)."""

    n_latents: int
    width: int
    n_heads: int
    n_self_layers: int
    #: Fourier frequencies of the point and normal coordinates
    n_frequencies: int
    #: cloud points fed to the encoder (a seeded subsample of the stored 10,000)
    n_points: int
    #: optional path to encoder weights the user supplies (safetensors); never downloaded
    pretrained: str | None = None


#: options that were switches and are now how every model is built
ALWAYS_ON = frozenset({"global_condition", "ordinal_output", "card_structure", "position_cascade"})


@dataclass(frozen=True)
class ModelConfig:
    d_model: int
    n_layers: int
    n_heads: int
    #: hidden size of the cascaded decoders' and the MOS/EOS heads' 2-layer MLPs
    decoder_hidden: int
    condition: ConditionConfig
    #: Fourier frequencies of each attribute's ordinal value added to the point encoder
    #: (0: the paper's lookup tables alone)
    ordinal_frequencies: int
    #: the cloud's three silhouettes (its occupancy seen along x, y and z, each a grid of
    #: this many cells a side, in the tokenizer's levels) added to the pooled condition
    #: through a zero-initialized linear map (0: off): the hair's extent handed to every
    #: token, not left for the Perceiver's latents to learn
    silhouettes: int = 0
    mlp_ratio: int = 4
    #: embedding size of each attribute (paper: 16)
    attr_dim: int = 16
    dropout: float = 0.0
    tokenizer: TokenizerConfig = field(default_factory=TokenizerConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """The config of ``d``. A key this version does not know is an option that was
        tried and removed (docs/experiments.md): a checkpoint that had it off loads, one
        that had it on is refused, since its weights need code that is gone. An option
        that became the only behaviour (:data:`ALWAYS_ON`) is the other way round."""
        d = dict(d)
        cond = ConditionConfig(**d.pop("condition"))
        tok = TokenizerConfig.from_dict(d.pop("tokenizer"))
        known = {f.name for f in fields(cls)}
        for key in sorted(set(d) - known):
            on = bool(d.pop(key))
            if on != (key in ALWAYS_ON):
                state = "off" if key in ALWAYS_ON else "on"
                raise ValueError(
                    f"model option {key!r} is {state}, which this version cannot build"
                )
        return cls(**d, condition=cond, tokenizer=tok)


#: the ``family`` of a config's model block: this project's network, or the official CHARM
#: network (:mod:`model.charm`)
FAMILIES = {"animehair": ModelConfig, "charm": CharmConfig}


def family_of(model: ModelConfig | CharmConfig) -> str:
    return next(name for name, kind in FAMILIES.items() if isinstance(model, kind))


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig | CharmConfig
    lr: float
    batch_size: int
    grad_accum: int
    max_steps: int
    warmup_steps: int
    eval_every: int
    checkpoint_every: int
    #: "auto": bf16 autocast on CUDA where supported and on CPUs with AMX, else fp32
    precision: str = "auto"
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.95)
    grad_clip: float = 1.0
    #: positive weights of the MOS / EOS losses (the official code's: one MOS per card,
    #: one EOS per 1-6K tokens is otherwise never learned at a 0.5 threshold)
    mos_pos_weight: float = 40.0
    eos_pos_weight: float = 2000.0
    #: the learning rate decays to this fraction of ``lr`` (cosine)
    min_lr_ratio: float = 0.1
    eval_batches: int = 4
    seed: int = 0
    #: hairstyles held in memory for length bucketing
    bucket_size: int = 64
    #: a checkpoint at least this often (minutes), so that a run cut short keeps its work
    checkpoint_minutes: float = 5.0
    #: the CHARM family: Michelangelo's ``shapevae-256.ckpt`` for its frozen encoder, as the
    #: official training starts from (None: the seeded random encoder, frozen all the same)
    shape_vae: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, CharmConfig):
            return
        for name in ("mos_pos_weight", "eos_pos_weight"):
            given, default = getattr(self, name), TrainConfig.__dataclass_fields__[name].default
            if given not in (default, getattr(self.model, name)):
                raise UserError(
                    f"{name} {given}: the CHARM family reads its model block's "
                    f"(model.{name}), as the official config holds it"
                )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"]["family"] = family_of(self.model)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """As :meth:`ModelConfig.from_dict`: a removed option must have been off."""
        d = dict(d)
        model = dict(d.pop("model"))
        family = model.pop("family", "animehair")
        if family not in FAMILIES:
            raise ValueError(f"model family {family!r}{nearest(family, FAMILIES)}")
        model = FAMILIES[family].from_dict(model)
        known = {f.name for f in fields(cls)}
        for key in sorted(set(d) - known):
            if d.pop(key):
                raise ValueError(f"training option {key!r} is on, and this version has none")
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        return cls(model=model, **d)


def cpu_tiny() -> TrainConfig:
    """A small model for 2 CPU cores: the DVC ``train`` stage's demonstration,
    the tests, and ``benchmarks.learn``'s 30-minute runs."""
    model = ModelConfig(
        d_model=128,
        n_layers=2,
        n_heads=4,
        decoder_hidden=128,
        ordinal_frequencies=8,
        silhouettes=16,
        condition=ConditionConfig(
            n_latents=32, width=128, n_heads=4, n_self_layers=1, n_frequencies=8, n_points=1024
        ),
    )
    return TrainConfig(
        model=model,
        lr=2e-3,
        batch_size=4,
        grad_accum=1,
        max_steps=300,
        warmup_steps=20,
        eval_every=50,
        checkpoint_every=100,
    )


def cpu_small() -> TrainConfig:
    """A wider, deeper model for longer CPU runs (``benchmarks.learn --preset cpu_small``)."""
    model = ModelConfig(
        d_model=256,
        n_layers=4,
        n_heads=4,
        decoder_hidden=256,
        ordinal_frequencies=8,
        condition=ConditionConfig(
            n_latents=64, width=192, n_heads=4, n_self_layers=1, n_frequencies=8, n_points=2048
        ),
    )
    return TrainConfig(
        model=model,
        lr=2e-3,
        batch_size=4,
        grad_accum=1,
        max_steps=4000,
        warmup_steps=100,
        eval_every=50,
        checkpoint_every=500,
    )


def gpu_large() -> TrainConfig:
    """For a GPU (bf16, DDP): the paper's size (6 layers, 768 wide), not its architecture.

    The official network uses GateLoop layers, relative positions and other heads; this
    one is the same pre-norm transformer as the CPU presets, with learned absolute
    positions, scaled up (README, "The model")."""
    model = ModelConfig(
        d_model=768,
        n_layers=6,
        n_heads=12,
        decoder_hidden=768,
        ordinal_frequencies=8,
        condition=ConditionConfig(
            n_latents=256, width=768, n_heads=12, n_self_layers=4, n_frequencies=8, n_points=4096
        ),
    )
    return TrainConfig(
        model=model,
        lr=1e-4,
        batch_size=16,
        grad_accum=4,
        max_steps=200_000,
        warmup_steps=2000,
        eval_every=2000,
        checkpoint_every=5000,
    )


def charm_tiny() -> TrainConfig:
    """The official CHARM network at the width of ``cpu_tiny`` (128, 2 layers) for 2 CPU
    cores: one GateLoop layer, 2 heads of 64, a 64-wide Michelangelo encoder of 2 layers
    over the official 4096 cloud points. Training numbers as ``cpu_tiny``'s."""
    model = CharmConfig(
        dim=128,
        attn_depth=2,
        attn_heads=2,
        coarse_pre_gateloop_depth=1,
        shape_condition_dim=64,
        shape_vae=ShapeVAEConfig(width=64, heads=4, num_encoder_layers=2, num_decoder_layers=2),
    )
    return dataclasses.replace(cpu_tiny(), model=model)


def charm_large() -> TrainConfig:
    """The official network as released (``configs/train.yml``: 768 wide, 6 layers, the
    full Michelangelo encoder, frozen) with ``gpu_large``'s training numbers."""
    return dataclasses.replace(gpu_large(), model=CharmConfig())


PRESETS = {
    "cpu_tiny": cpu_tiny,
    "cpu_small": cpu_small,
    "gpu_large": gpu_large,
    "charm_tiny": charm_tiny,
    "charm_large": charm_large,
}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(name_or_path: str, overrides: dict | None = None) -> TrainConfig:
    """A preset name (:data:`PRESETS`) or a YAML/JSON file,
    with optional nested overrides. A file may name ``preset:`` to start from and
    override any key below it."""
    if name_or_path in PRESETS:
        base = PRESETS[name_or_path]().to_dict()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise UserError(
                f"no preset or config file {name_or_path!r}{nearest(name_or_path, PRESETS)}; "
                f"presets: {', '.join(PRESETS)}"
            )
        raw = (
            yaml.safe_load(path.read_text())
            if path.suffix in (".yaml", ".yml")
            else json.loads(path.read_text())
        )
        base = PRESETS[raw.pop("preset", "cpu_tiny")]().to_dict()
        base = _merge(base, raw)
    if overrides:
        base = _merge(base, overrides)
    return TrainConfig.from_dict(base)
