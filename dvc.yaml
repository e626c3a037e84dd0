# The AnimeHair data path: one stage per step (docs/architecture.md). Paths come from params.yaml;
# each stage's deps are every project module its command imports (tests/test_dvc_deps.py).
stages:
  synthesize:
    cmd: python -m stages.synthesize
    deps:
    - pipeline/formats/glb.py
    - pipeline/formats/gltf.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/cards.py
    - pipeline/geometry/frames.py
    - pipeline/geometry/libm.py
    - pipeline/geometry/shapes.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/synthesize/
    params:
    - input.dir
    - synthesize.n
    - synthesize.seed
    - synthesize.share_vrm0
    - synthesize.share_skinned
    - synthesize.share_minor_defects
    - synthesize.share_low_recall
    - synthesize.share_outlier
    - synthesize.share_too_many_points
    - synthesize.share_truncated
    - synthesize.share_random_bytes
    - synthesize.share_no_hair
    - synthesize.share_nan
    - synthesize.share_duplicate
    - synthesize.style_long_straight
    - synthesize.style_bob
    - synthesize.style_short_spiky
    - synthesize.style_ponytail
    - synthesize.style_twin_tails
    - synthesize.style_side_buns
    - synthesize.style_wavy_long
    - synthesize.style_hime
    - synthesize.style_fringe
    - synthesize.style_short_straight
    - synthesize.bangs_swept
    - synthesize.bangs_parted
    - synthesize.bangs_asymmetric
    - synthesize.head_scale
    - synthesize.length_scale
    - synthesize.curl_scale
    - synthesize.cards_scale
    - synthesize.width_scale
    - synthesize.spacing_scale
    - synthesize.crown_scale
    outs:
    - ${synthesize.out}
  extract:
    cmd: python -m stages.extract
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/gltf.py
    - pipeline/formats/provenance.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/extract.py
    - ${input.dir}
    params:
    - extract.include
    - extract.exclude
    - extract.max_vertices
    - extract.max_faces
    - extract.max_file_bytes
    - extract.max_json_bytes
    - extract.max_nodes
    - extract.max_primitives
    - extract.partition_size
    - extract.hair_only_extent
    - extract.hair_only_top_z
    - license.require
    outs:
    - ${extract.out}
  merge:
    cmd: python -m stages.merge
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/near.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/merge.py
    - ${extract.out}
    params:
    - merge.seam_tolerance
    - merge.max_cell_vertices
    outs:
    - ${merge.out}
  split:
    cmd: python -m stages.split
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/split.py
    - ${merge.out}
    outs:
    - ${split.out}
  units:
    cmd: python -m stages.units
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/fusion.py
    - pipeline/geometry/rings.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/units.py
    - ${split.out}
    params:
    - units.min_rings
    outs:
    - ${units.out}
  gates:
    cmd: python -m stages.gates
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/shapes.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/gates.py
    - ${units.out}
    params:
    - gates.min_recall
    - gates.max_width_thickness
    - gates.max_points
    outs:
    - ${gates.out}
  standardize:
    cmd: python -m stages.standardize
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/shapes.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/standardize.py
    - ${gates.out}
    outs:
    - ${standardize.out}
  parameterize:
    cmd: python -m stages.parameterize
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/frames.py
    - pipeline/geometry/shapes.py
    - pipeline/run/claims.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - pipeline/run/runner.py
    - schemas/__init__.py
    - stages/parameterize.py
    - ${standardize.out}
    params:
    - parameterize.anchor_percentile
    outs:
    - ${parameterize.out}
  shards:
    cmd: python -m stages.shards
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/dataset_card.py
    - pipeline/dataset/records.py
    - pipeline/dataset/render.py
    - pipeline/dataset/statistics.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/run/errors.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/shards.py
    - ${parameterize.out}
    params:
    - extract.include
    - extract.exclude
    - extract.max_vertices
    - extract.max_faces
    - extract.max_file_bytes
    - extract.max_json_bytes
    - extract.max_nodes
    - extract.max_primitives
    - extract.partition_size
    - extract.hair_only_extent
    - extract.hair_only_top_z
    - license.require
    - merge.seam_tolerance
    - merge.max_cell_vertices
    - units.min_rings
    - gates.min_recall
    - gates.max_width_thickness
    - gates.max_points
    - parameterize.anchor_percentile
    - shards.hairstyles_per_shard
    - shards.row_group_size
    - shards.test_size
    - shards.val_size
    - shards.hash_quantum
    - shards.train_list
    outs:
    - ${shards.out}
    metrics:
    - ${shards.metrics}:
        cache: false
  pointclouds:
    cmd: python -m stages.pointclouds
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/cards.py
    - pipeline/geometry/frames.py
    - pipeline/geometry/libm.py
    - pipeline/geometry/surface.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/pointclouds.py
    - ${shards.out}
    params:
    - pointclouds.n_points
    - pointclouds.seed
    outs:
    - ${pointclouds.out}
  stats:
    cmd: python -m stages.stats
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/render.py
    - pipeline/dataset/statistics.py
    - pipeline/geometry/arrays.py
    - pipeline/run/errors.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/stats.py
    - ${shards.out}
    outs:
    - ${stats.out}:
        cache: false
    metrics:
    - ${stats.metrics}:
        cache: false
  report:
    cmd: python -m stages.report
    deps:
    - pipeline/dataset/arrow.py
    - pipeline/dataset/export.py
    - pipeline/dataset/html_report.py
    - pipeline/dataset/records.py
    - pipeline/dataset/render.py
    - pipeline/dataset/statistics.py
    - package-lock.json
    - pipeline/dataset/viewer.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/cards.py
    - pipeline/geometry/frames.py
    - pipeline/geometry/libm.py
    - pipeline/geometry/shapes.py
    - pipeline/run/errors.py
    - pipeline/run/executor.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/report.py
    - ${shards.out}
    - ${split.out}
    outs:
    - ${report.out}
  train:
    cmd: python -m stages.train
    deps:
    - model/
    - pipeline/dataset/arrow.py
    - pipeline/dataset/records.py
    - pipeline/formats/provenance.py
    - pipeline/run/errors.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/train.py
    - ${shards.out}
    - ${pointclouds.out}
    params:
    - train.config
    - train.max_steps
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
    - model/
    - pipeline/dataset/arrow.py
    - pipeline/dataset/export.py
    - pipeline/dataset/readers.py
    - pipeline/dataset/records.py
    - pipeline/dataset/render.py
    - pipeline/formats/provenance.py
    - pipeline/geometry/arrays.py
    - pipeline/geometry/cards.py
    - pipeline/geometry/frames.py
    - pipeline/geometry/libm.py
    - pipeline/geometry/shapes.py
    - pipeline/geometry/surface.py
    - pipeline/run/errors.py
    - pipeline/run/io.py
    - pipeline/run/layout.py
    - pipeline/run/params.py
    - schemas/__init__.py
    - stages/evaluate.py
    - ${train.out}
    - ${shards.out}
    - ${pointclouds.out}
    params:
    - evaluate.max_hairstyles
    - evaluate.max_tokens
    - evaluate.temperature
    - evaluate.seed
    outs:
    - ${evaluate.out}
    metrics:
    - ${evaluate.metrics}:
        cache: false
plots:
- plots/stats/histograms.png
- data/evaluate/contact_sheet.png
- data/evaluate/roots.png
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
