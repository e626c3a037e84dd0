"""The configuration of the official CHARM network: its ``model`` block and Michelangelo's
shape-VAE parameters. Light to import (no torch): the training configs hold it."""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field

from model.tokenizer import Piecewise


@dataclass(frozen=True)
class ShapeVAEConfig:
    """``shape_module_cfg.params`` of ``shapevae-256.yaml``."""

    num_latents: int = 256
    embed_dim: int = 64
    point_feats: int = 3
    num_freqs: int = 8
    include_pi: bool = False
    heads: int = 12
    width: int = 768
    num_encoder_layers: int = 8
    num_decoder_layers: int = 16
    qkv_bias: bool = False
    clip_dim: int = 768


#: points of the condition cloud (the official dataset's ``pc_num``)
CLOUD_POINTS = 4096
#: values of the official batch that are no control point
PAD_ID, SPLIT_ID = -1.0, -2.0


@dataclass(frozen=True)
class CharmConfig:
    """The model block of the official ``configs/train.yml`` (its defaults here)."""

    translation_x: Piecewise = Piecewise((-0.501, -0.1, 0.1, 0.501), (96, 320, 96))
    translation_y: Piecewise = Piecewise((-0.501, 0.0, 0.3, 0.501), (96, 160, 256))
    translation_z: Piecewise = Piecewise((-0.501, -0.15, 0.1, 0.501), (96, 320, 96))
    width: Piecewise = Piecewise((0.0, 0.03, 0.1), (64, 64))
    thickness: Piecewise = Piecewise((0.0, 0.02, 0.1), (64, 64))
    dim_translation_embed: int = 16
    dim_width_embed: int = 16
    dim_thickness_embed: int = 16
    dim: int = 768
    attn_depth: int = 6
    attn_heads: int = 6
    attn_dim_head: int = 64
    attn_num_mem_kv: int = 4
    max_token_len: int = 8192
    coarse_pre_gateloop_depth: int = 3
    gateloop_use_heinsen: bool = False
    shape_condition_dim: int = 768
    shape_vae: ShapeVAEConfig = field(default_factory=ShapeVAEConfig)
    #: loss weights and the BCE positive weights
    loss_weight: tuple[tuple[str, float], ...] = (
        ("eos", 1.0),
        ("mos", 1.0),
        ("width", 1.0),
        ("thickness", 1.0),
        ("translation", 1.0),
    )
    eos_pos_weight: float = 2000.0
    mos_pos_weight: float = 40.0

    def __post_init__(self) -> None:
        if self.shape_condition_dim != self.shape_vae.width:
            raise ValueError(
                f"shape_condition_dim {self.shape_condition_dim} is not the shape encoder's "
                f"width {self.shape_vae.width}"
            )

    @classmethod
    def from_official(cls, kwargs: dict, shape_vae: dict | None = None) -> CharmConfig:
        """From the official model kwargs (``configs/*.yml``'s ``model`` block, or a JSON
        of them) and Michelangelo's ``shape_module_cfg.params`` overrides."""
        kw = {k: v for k, v in kwargs.items() if k not in UNREAD_OPTIONS}
        for key, setting in FIXED_OPTIONS.items():
            if key in kw and kw.pop(key) != setting:
                raise ValueError(f"CHARM option {key} is supported as {setting!r} only")
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for name in PIECEWISE:
            edges = kw.pop(f"continuous_range_{name}", None)
            bins = kw.pop(f"num_discrete_{name}", None)
            base = defaults[name]
            kw[name] = Piecewise(
                tuple(float(e) for e in (base.edges if edges is None else edges)),
                tuple(int(b) for b in (base.levels if bins is None else bins)),
            )
        weights = dict(kw.pop("loss_weight", None) or {})
        unknown = sorted(set(kw) - set(defaults))
        if unknown:
            raise ValueError(f"unknown CHARM model option(s): {', '.join(unknown)}")
        lw = dict(defaults["loss_weight"])
        lw.update({k: float(weights[k]) for k in lw if k in weights})
        return cls(
            **kw,
            shape_vae=dataclasses.replace(ShapeVAEConfig(), **(shape_vae or {})),
            loss_weight=tuple(lw.items()),
            eos_pos_weight=float(weights.get("eos_ce_weight", defaults["eos_pos_weight"])),
            mos_pos_weight=float(weights.get("mos_ce_weight", defaults["mos_pos_weight"])),
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CharmConfig:
        """The inverse of :meth:`to_dict` (a checkpoint's or a config file's form)."""
        d = dict(d)
        for name in PIECEWISE:
            if name in d and isinstance(d[name], dict):
                p = d[name]
                d[name] = Piecewise(tuple(map(float, p["edges"])), tuple(map(int, p["levels"])))
        if "shape_vae" in d:
            d["shape_vae"] = ShapeVAEConfig(**d["shape_vae"])
        if "loss_weight" in d:
            lw = d["loss_weight"]
            d["loss_weight"] = tuple(
                (str(k), float(v)) for k, v in (lw.items() if isinstance(lw, dict) else lw)
            )
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown CHARM model option(s): {', '.join(unknown)}")
        return cls(**d)


#: the attributes with a piecewise discretization, in embedding order ("xyzwt")
PIECEWISE = ("translation_x", "translation_y", "translation_z", "width", "thickness")
#: official options this network supports in one setting only (name: that setting)
FIXED_OPTIONS = {
    "embed_order": "xyzwt",
    "dropout": 0.0,
    "shape_cond_with_cross_attn": False,
    "shape_cond_with_film": False,
    "shape_cond_with_cat": True,
    "shape_condition_model_type": "michelangelo",
}
#: official options that nothing reads
UNREAD_OPTIONS = frozenset({"name", "shape_condition_len"})
