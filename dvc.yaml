# The AnimeHair data path: one stage per step (DESIGN section 3). Paths come from params.yaml.
stages:
  synthesize:
    cmd: python -m stages.synthesize
    deps:
      - stages/synthesize.py
      - pipeline/cards.py
      - pipeline/gltf.py
    params:
      - input.dir
      - synthesize
    outs:
      - ${synthesize.out}

  extract:
    cmd: python -m stages.extract
    deps:
      - stages/extract.py
      - pipeline/gltf.py
      - pipeline/stage.py
      - pipeline/records.py
      - schemas/__init__.py
      - ${input.dir}
    params:
      - extract
      - execution
    outs:
      - ${extract.out}

  merge:
    cmd: python -m stages.merge
    deps:
      - stages/merge.py
      - pipeline/stage.py
      - ${extract.out}
    params:
      - merge
    outs:
      - ${merge.out}

  split:
    cmd: python -m stages.split
    deps:
      - stages/split.py
      - pipeline/stage.py
      - ${merge.out}
    params:
      - split
    outs:
      - ${split.out}

  units:
    cmd: python -m stages.units
    deps:
      - stages/units.py
      - pipeline/stage.py
      - ${split.out}
    params:
      - units
    outs:
      - ${units.out}

  gates:
    cmd: python -m stages.gates
    deps:
      - stages/gates.py
      - pipeline/stage.py
      - ${units.out}
    params:
      - gates
    outs:
      - ${gates.out}

  standardize:
    cmd: python -m stages.standardize
    deps:
      - stages/standardize.py
      - pipeline/stage.py
      - ${gates.out}
    params:
      - standardize
    outs:
      - ${standardize.out}

  parameterize:
    cmd: python -m stages.parameterize
    deps:
      - stages/parameterize.py
      - pipeline/cards.py
      - pipeline/stage.py
      - ${standardize.out}
    params:
      - parameterize
    outs:
      - ${parameterize.out}

  shards:
    cmd: python -m stages.shards
    deps:
      - stages/shards.py
      - pipeline/records.py
      - ${parameterize.out}
    params:
      - shards
    outs:
      - ${shards.out}
    metrics:
      - metrics/shards.json:
          cache: false

  pointclouds:
    cmd: python -m stages.pointclouds
    deps:
      - stages/pointclouds.py
      - pipeline/cards.py
      - ${shards.out}
    params:
      - pointclouds
    outs:
      - ${pointclouds.out}

  stats:
    cmd: python -m stages.stats
    deps:
      - stages/stats.py
      - ${shards.out}
    params:
      - stats
    outs:
      - ${stats.out}:
          cache: false
    metrics:
      - metrics/stats.json:
          cache: false

  train:
    cmd: python -m stages.train
    deps:
      - stages/train.py
      - model/
      - ${shards.out}
      - ${pointclouds.out}
    params:
      - train
    outs:
      - ${train.out}
    metrics:
      - ${train.live}/metrics.json:
          cache: false
    plots:
      - ${train.live}/plots/metrics:
          cache: false
          x: step

  evaluate:
    cmd: python -m stages.evaluate
    deps:
      - stages/evaluate.py
      - model/
      - ${train.out}
      - ${shards.out}
      - ${pointclouds.out}
    params:
      - evaluate
    outs:
      - ${evaluate.out}
    metrics:
      - metrics/evaluate.json:
          cache: false

plots:
  - plots/stats/histograms.png
  - data/evaluate/contact_sheet.png
  - hist_x:
      y:
        plots/stats/hist_x.csv: count
      x: bin
      title: control point x
  - hist_y:
      y:
        plots/stats/hist_y.csv: count
      x: bin
      title: control point y
  - hist_z:
      y:
        plots/stats/hist_z.csv: count
      x: bin
      title: control point z
  - hist_width:
      y:
        plots/stats/hist_width.csv: count
      x: bin
      title: width
  - hist_thickness:
      y:
        plots/stats/hist_thickness.csv: count
      x: bin
      title: thickness
  - hist_cards:
      y:
        plots/stats/hist_cards.csv: count
      x: bin
      title: cards per hairstyle
  - hist_card_points:
      y:
        plots/stats/hist_card_points.csv: count
      x: bin
      title: points per card
  - hist_points:
      y:
        plots/stats/hist_points.csv: count
      x: bin
      title: points per hairstyle
  - hist_length:
      y:
        plots/stats/hist_length.csv: count
      x: bin
      title: hair length (longest card)
