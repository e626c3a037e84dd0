"""Model and training configurations (frozen dataclasses; named presets)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

from model.tokenizer import TokenizerConfig


@dataclass(frozen=True)
class ConditionConfig:
    """Perceiver-style point-cloud encoder (Michelangelo-like, trained from scratch)."""

    n_latents: int = 32
    width: int = 128
    n_heads: int = 4
    n_self_layers: int = 1
    n_frequencies: int = 8
    #: cloud points fed to the encoder (a seeded subsample of the stored 10,000)
    n_points: int = 4096
    #: optional path to encoder weights the user supplies (safetensors); never downloaded
    pretrained: str | None = None


@dataclass(frozen=True)
class ModelConfig:
    d_model: int = 128
    n_layers: int = 2
    n_heads: int = 4
    mlp_ratio: int = 4
    #: embedding size of each attribute (paper: 16)
    attr_dim: int = 16
    #: hidden size of the cascaded decoders' 2-layer MLPs (paper: the model width)
    decoder_hidden: int = 128
    dropout: float = 0.0
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    tokenizer: TokenizerConfig = field(default_factory=TokenizerConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        cond = ConditionConfig(**d.pop("condition"))
        tok = TokenizerConfig.from_dict(d.pop("tokenizer"))
        return cls(**d, condition=cond, tokenizer=tok)


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    lr: float = 1e-4
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.95)
    batch_size: int = 4
    grad_accum: int = 1
    grad_clip: float = 1.0
    max_steps: int = 200
    warmup_steps: int = 20
    #: "auto": bf16 autocast on CUDA where supported (and on CPUs with AMX), else fp32
    precision: str = "auto"
    mos_pos_weight: float = 1.0
    eos_pos_weight: float = 1.0
    eval_every: int = 50
    eval_batches: int = 4
    checkpoint_every: int = 100
    seed: int = 0
    #: hairstyles held in memory for length bucketing
    bucket_size: int = 64
    num_workers: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        model = ModelConfig.from_dict(d.pop("model"))
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        return cls(model=model, **d)


def tiny() -> TrainConfig:
    """Trains in minutes on 2 CPU cores (the DVC `train` stage and CI)."""
    model = ModelConfig(
        d_model=128,
        n_layers=2,
        n_heads=4,
        decoder_hidden=128,
        condition=ConditionConfig(n_latents=32, width=128, n_points=1024),
    )
    return TrainConfig(
        model=model,
        lr=1e-3,
        batch_size=4,
        max_steps=150,
        warmup_steps=10,
        eval_every=25,
        checkpoint_every=50,
    )


def paper() -> TrainConfig:
    """The paper's transformer: 6 layers, 768 hidden; for a GPU (bf16, DDP)."""
    model = ModelConfig(
        d_model=768,
        n_layers=6,
        n_heads=12,
        decoder_hidden=768,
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


PRESETS = {"tiny": tiny, "paper": paper}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(name_or_path: str, overrides: dict | None = None) -> TrainConfig:
    """A preset name (``tiny``, ``paper``) or a YAML/JSON file, with optional nested overrides.

    A file may name ``preset:`` to start from and override any key below it.
    """
    if name_or_path in PRESETS:
        base = PRESETS[name_or_path]().to_dict()
    else:
        path = Path(name_or_path)
        raw = (
            yaml.safe_load(path.read_text())
            if path.suffix in (".yaml", ".yml")
            else json.loads(path.read_text())
        )
        base = PRESETS[raw.pop("preset", "tiny")]().to_dict()
        base = _merge(base, raw)
    if overrides:
        base = _merge(base, overrides)
    return TrainConfig.from_dict(base)
