"""Checkpoints: weights in safetensors, the full config and tokenizer edges in its metadata.

A checkpoint alone rebuilds the model (``load``). The optimizer state for resuming
lives beside it (``<name>.optim.pt``).
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import torch

from model.charm_config import CharmConfig
from model.config import ModelConfig, TrainConfig, family_of
from model.network import HairTransformer

#: the ``format`` of this project's checkpoints (their safetensors metadata)
FORMAT = "animehair-charm-1"


def build(model: ModelConfig | CharmConfig) -> torch.nn.Module:
    """The network of a model config: this project's, or the official CHARM network."""
    if isinstance(model, CharmConfig):
        from model.charm import CharmNetwork

        return CharmNetwork(model)
    return HairTransformer(model)


def save(
    path: str | Path,
    model: torch.nn.Module,
    cfg: TrainConfig,
    *,
    step: int,
    optimizer: torch.optim.Optimizer | None = None,
    extra: dict | None = None,
) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    meta = {
        "config": json.dumps(cfg.to_dict()),
        "step": str(step),
        "family": family_of(cfg.model),
        "format": FORMAT,
    }
    if extra:
        meta["extra"] = json.dumps(extra)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(safetensors_bytes(state, meta))
    tmp.replace(path)
    if optimizer is not None:
        opt_tmp = path.with_name(f".{path.stem}.optim.tmp-{os.getpid()}")
        torch.save({"optimizer": optimizer.state_dict(), "step": step}, opt_tmp)
        opt_tmp.replace(optimizer_path(path))
    return path


def safetensors_bytes(state: dict[str, torch.Tensor], metadata: dict[str, str]) -> bytes:
    """The safetensors file of ``state`` with its metadata keys in sorted order.

    safetensors writes the metadata from a Rust ``HashMap``, in an order that changes from
    one call to the next, so the same weights gave files of different bytes and DVC saw a
    new model after every retraining. The header is written again with the metadata
    sorted; the tensors' entries and data are left as they are (their offsets count from
    the end of the header).
    """
    from safetensors.torch import save

    raw = save(state, metadata=metadata)
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    if "__metadata__" in header:
        header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode()
    text += b" " * (-len(text) % 8)  # the data starts 8-byte aligned, as safetensors pads it
    return struct.pack("<Q", len(text)) + text + raw[8 + n :]


def optimizer_path(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}.optim.pt")


def read_metadata(path: str | Path) -> dict:
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as fh:
        return dict(fh.metadata() or {})


def is_project_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` is a checkpoint this project wrote (else, perhaps, an official one)."""
    try:
        return read_metadata(path).get("format") == FORMAT
    except Exception:  # not safetensors at all
        return False


def load(
    path: str | Path, *, device: str | torch.device = "cpu"
) -> tuple[torch.nn.Module, TrainConfig, int]:
    """Model, training config and step of a checkpoint."""
    from safetensors.torch import load_file

    from pipeline.run.errors import UserError, existing_file

    existing_file(path, "checkpoint")
    if not is_project_checkpoint(path):
        raise UserError(
            f"{path}: not a checkpoint of this project (an official one: animehair sample)"
        )
    meta = read_metadata(path)
    cfg = TrainConfig.from_dict(json.loads(meta["config"]))
    # weights come from the checkpoint, never from a configured pretrained path
    import dataclasses

    spec = cfg.model
    if isinstance(spec, ModelConfig):
        spec = dataclasses.replace(
            spec, condition=dataclasses.replace(spec.condition, pretrained=None)
        )
    model = build(spec)
    model.load_state_dict(load_file(str(path)))
    return model.to(device), cfg, int(meta["step"])
