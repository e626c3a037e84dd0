"""Model and training configurations (frozen dataclasses; named presets).

The presets are the one place a model or training number is written: every field a
preset sets has no default here. A YAML/JSON config file names the preset it starts
from (``preset: small``) and overrides keys below it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from model.tokenizer import TokenizerConfig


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
    #: the pooled condition added to every token's input too (else only the prefix)
    global_condition: bool = False
    #: the decoders' logits get an ordinal term over the same Fourier features
    ordinal_output: bool = False
    #: every token's input also gets embeddings of its point's index within its card and
    #: of the number of cards before it (counted from the kinds, so free at sampling)
    card_structure: bool = False
    #: every point token's input also gets the offsets and normals of the k cloud points
    #: nearest to it (0: off): where the hair surface goes on from this point, and whether
    #: it does, read straight from the condition rather than through attention
    local_neighbours: int = 0
    #: the position decoder is a cascade too: y is decoded given x, and z given x and y
    #: (else the three are independent given f_i). A root's distribution is a ring round
    #: the head; the product of its three marginals puts mass, and the greedy argmax,
    #: where no root is. On in every preset (README: 30-minute Chamfer 0.0085 and 0.0112
    #: with it, 0.0105 and 0.0214 without)
    position_cascade: bool = False
    #: in training, each hairstyle's condition is replaced by a learned null condition
    #: with this probability (0: off); sampling can then guide by the difference
    #: (classifier-free guidance, ``SampleConfig.guidance``)
    condition_dropout: float = 0.0
    #: the cloud's three silhouettes (its occupancy seen along x, y and z, each a grid of
    #: this many cells a side, in the tokenizer's levels) added to the pooled condition
    #: through a zero-initialized linear map (0: off): the hair's extent handed to every
    #: token, not left for the Perceiver's latents to learn. 16 in ``tiny`` (README:
    #: 30-minute Chamfer 0.0071-0.0103 over four seeds, median 0.0084, against 0.0085-0.0112,
    #: median 0.0098, without)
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
        tried and removed (the README says which): a checkpoint that had it off loads,
        one that had it on is refused, since its weights need code that is gone."""
        d = dict(d)
        cond = ConditionConfig(**d.pop("condition"))
        tok = TokenizerConfig.from_dict(d.pop("tokenizer"))
        known = {f.name for f in fields(cls)}
        for key in sorted(set(d) - known):
            if d.pop(key):
                raise ValueError(f"model option {key!r} is on, and this version has no such option")
        return cls(**d, condition=cond, tokenizer=tok)


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig
    lr: float
    batch_size: int
    grad_accum: int
    max_steps: int
    warmup_steps: int
    eval_every: int
    checkpoint_every: int
    #: standard deviation, in levels, of the ordinal targets (0: one-hot)
    label_sigma: float
    #: "auto": bf16 autocast on CUDA where supported and on CPUs with AMX, else fp32
    precision: str = "auto"
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.95)
    grad_clip: float = 1.0
    #: positive weights of the MOS / EOS losses (the official code's: one MOS per card,
    #: one EOS per 1-6K tokens is otherwise never learned at a 0.5 threshold)
    mos_pos_weight: float = 40.0
    eos_pos_weight: float = 2000.0
    #: the share of training samples that restart at a random later card: SOS, then that
    #: card onwards, at its positions and card number in the whole sequence. The cards
    #: before it are left out, so its root and shape must come from the cloud, as the
    #: first card's must when sampling (0: every sample whole)
    restart_prob: float = 0.0
    #: squeeze and stretch every training sample, hairstyle and cloud alike: x and z by
    #: one factor, y by another, each drawn in 1 +- this per sample and epoch (the
    #: augmentation the paper leaves to future work; 0: as built)
    augment_scale: float = 0.0
    #: the share of training samples whose first card is another hairstyle's (the one the
    #: reader gave before), its tokens not scored: the cards after it must follow the
    #: cloud, not a first card of another style, as a greedy sample's must after a wrong
    #: first card (0: every sample its own)
    foreign_first_card: float = 0.0
    #: the learning rate decays to this fraction of ``lr`` (cosine)
    min_lr_ratio: float = 0.1
    #: the weights validated and saved are an exponential moving average of the trained
    #: ones with this decay per step (0: the trained weights)
    ema_decay: float = 0.0
    eval_batches: int = 4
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
    """Trains in minutes on 2 CPU cores (the DVC ``train`` stage and CI)."""
    model = ModelConfig(
        d_model=128,
        n_layers=2,
        n_heads=4,
        decoder_hidden=128,
        ordinal_frequencies=8,
        global_condition=True,
        ordinal_output=True,
        card_structure=True,
        position_cascade=True,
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
        label_sigma=0.0,
    )


def small() -> TrainConfig:
    """Learns the distribution of a 1,000-character corpus in 30 minutes on 2 CPU cores
    (``python -m benchmarks.learn``)."""
    model = ModelConfig(
        d_model=256,
        n_layers=4,
        n_heads=4,
        decoder_hidden=256,
        ordinal_frequencies=8,
        global_condition=True,
        ordinal_output=True,
        card_structure=True,
        position_cascade=True,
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
        label_sigma=0.0,
    )


def paper() -> TrainConfig:
    """The paper's transformer: 6 layers, 768 hidden; for a GPU (bf16, DDP)."""
    model = ModelConfig(
        d_model=768,
        n_layers=6,
        n_heads=12,
        decoder_hidden=768,
        ordinal_frequencies=8,
        global_condition=True,
        ordinal_output=True,
        card_structure=True,
        position_cascade=True,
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
        label_sigma=0.0,
    )


PRESETS = {"tiny": tiny, "small": small, "paper": paper}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(name_or_path: str, overrides: dict | None = None) -> TrainConfig:
    """A preset name (``tiny``, ``small``, ``paper``) or a YAML/JSON file, with optional
    nested overrides. A file may name ``preset:`` to start from and override any key below
    it."""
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
