"""The official CHARM files: its checkpoints, its configs, ``hair_reform.ply`` and
``hair.json``.

- ``charm.safetensors`` as published may be a torch pickle despite its name (the official
  ``infer.py`` reads it with ``torch.load``), may hold its weights under ``state_dict``
  (Lightning) or a ``model.`` / ``module.`` prefix, and may lack the frozen Michelangelo
  encoder, whose weights then come from ``shapevae-256.ckpt``.
- The config is the official ``model`` block (``configs/infer.yml``) as YAML, or a JSON of
  its kwargs with the Michelangelo overrides (the form of the reference fixture's
  ``tiny_config.json``); without one, the official defaults.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from model.charm import CharmConfig, CharmNetwork
from pipeline.run.errors import UserError

#: where the frozen encoder's weights sit in the network (``model.`` + their names in
#: shapevae-256.ckpt, once its Lightning ``model.`` prefix is gone)
CONDITIONER = "conditioner.model."


class CheckpointError(UserError):
    """A checkpoint that cannot be read, or does not match its config."""


def read_config(path: str | Path | None) -> CharmConfig:
    """The network config of an official YAML (``model:`` block) or JSON file."""
    if path is None:
        return CharmConfig()
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() == ".json":
        data = json.loads(text)
    else:
        import yaml

        data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: not a CHARM config (a mapping of model options)")
    model = data.get("model", data)
    vae = data.get("michelangelo_shape_module_cfg_params_overrides") or model.get("shape_vae")
    model = {k: v for k, v in model.items() if k != "shape_vae"}
    try:
        return CharmConfig.from_official(model, vae)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: {exc}") from None


def read_state(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file or of a torch pickle, prefixes removed."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        from safetensors.torch import load_file

        state = load_file(str(path))
    except Exception:  # not safetensors: the official loader's torch.load
        try:  # from an open file: given the path, torch.load goes by the suffix
            with path.open("rb") as fh:
                state = torch.load(fh, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise CheckpointError(
                f"{path}: neither safetensors nor a torch checkpoint "
                f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
            ) from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: holds no tensor dictionary")
    for prefix in ("module.", "model."):
        if state and all(k.startswith(prefix) for k in state) and "sos_token" not in state:
            state = {k[len(prefix) :]: v for k, v in state.items()}
    return state


def load_network(
    checkpoint: str | Path,
    *,
    shape_vae: str | Path | None = None,
    config: str | Path | CharmConfig | None = None,
) -> CharmNetwork:
    """An official checkpoint (and the shape VAE's, where it lacks the encoder) in the
    network of ``config``; every tensor must match, or the first that does not is named."""
    cfg = config if isinstance(config, CharmConfig) else read_config(config)
    state = read_state(checkpoint)
    if shape_vae is not None:
        state = {**_encoder_state(shape_vae), **_less_encoder(state)}
    net = CharmNetwork(cfg)
    _load_matching(net, state, checkpoint, hint=" (give --shape-vae)")
    return net.eval()


def load_shape_vae(net: CharmNetwork, shape_vae: str | Path) -> None:
    """Michelangelo's ``shapevae-256.ckpt`` into the network's frozen encoder (the official
    training starts from it); the rest of the network is left as it is."""
    state = {**_less_encoder(net.state_dict()), **_encoder_state(shape_vae)}
    _load_matching(net, state, shape_vae, hint="")


def _encoder_state(shape_vae: str | Path) -> dict[str, torch.Tensor]:
    """The shape VAE's tensors under their names in the network."""
    return {
        CONDITIONER + "model." + k: v
        for k, v in read_state(shape_vae).items()
        if k.startswith("shape_model.") or k == "shape_projection"
    }


def _less_encoder(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if not k.startswith(CONDITIONER)}


def _load_matching(net: CharmNetwork, state: dict, source, *, hint: str) -> None:
    """``state`` into ``net``: every tensor there with its shape and nothing else, or the
    first that is not is named."""
    want = net.state_dict()
    for name, tensor in want.items():
        if name not in state:
            extra = hint if name.startswith("conditioner.") else ""
            raise CheckpointError(f"{source}: tensor {name} is missing{extra}")
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise CheckpointError(
                f"{source}: tensor {name} has shape {tuple(state[name].shape)}, "
                f"the config gives {tuple(tensor.shape)}"
            )
    unknown = sorted(set(state) - set(want))
    if unknown:
        raise CheckpointError(f"{source}: tensor {unknown[0]} is not in the network")
    net.load_state_dict({k: state[k].float() for k in want}, strict=True)


def hair_json(strands: list[np.ndarray]) -> list[dict]:
    """The official ``hair.json``: one ``{"shape": "square", "seq": [[x, y, z, w, t], ...]}``
    per strand, root first."""
    return [{"shape": "square", "seq": np.asarray(s, dtype=np.float64).tolist()} for s in strands]
