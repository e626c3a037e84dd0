"""Train: the CHARM transformer (the cpu_tiny preset by default) on the curated shards.

The model code lives in ``model/``; this DVC stage runs it with the configured preset
and logs its curves through DVCLive (``train.live``: ``dvc plots`` and ``dvc metrics``
read them there).
"""

from __future__ import annotations

import json
import logging

from pipeline.run.errors import stage_entry


@stage_entry("train")
def main() -> None:
    from dvclive import Live

    from model.config import load_config
    from model.train import train, without_clock
    from pipeline.run.params import load_params

    logging.basicConfig(level=logging.INFO)
    params = load_params()
    over = {} if params.train.max_steps is None else {"max_steps": params.train.max_steps}
    cfg = load_config(params.train.config, over)
    live = Live(dir=str(params.train.live), save_dvc_exp=False, dvcyaml=False, report=None)
    live.log_param("config", json.dumps(cfg.to_dict()))

    def log(row: dict) -> None:
        for k, v in without_clock(row).items():
            if k != "step":  # train_loss -> train/loss: one plot folder per split
                name = k.replace("_", "/", 1) if k.startswith(("train_", "val_")) else k
                live.log_metric(name, v)
        live.next_step()

    # the clock's figures go to train.clock, outside every DVC output: the same training
    # then writes the same bytes, and a second `dvc repro` leaves dvc.lock as it was
    metrics = train(
        cfg,
        params.shards.out,
        params.pointclouds.out,
        params.train.out,
        log=log,
        progress=False,
        clock=params.train.clock,
    )
    for k, v in without_clock(metrics).items():
        live.summary[k] = v
    live.end()


if __name__ == "__main__":
    main()
