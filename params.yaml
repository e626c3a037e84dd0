# One section per stage; flat values. Every default of the project lives here (the
# dataclasses of pipeline/run/params.py only declare the keys), and so does every artifact
# path (dvc.yaml reads them as ${section.key}).
input:
  dir: data/corpus          # point at a folder of real .vrm/.glb/.gltf files to skip synthesize

synthesize:
  out: data/corpus
  n: 200
  seed: 1
  share_vrm0: 0.3
  share_skinned: 0.5
  share_minor_defects: 0.08
  share_low_recall: 0.05
  share_outlier: 0.03
  share_too_many_points: 0.02
  share_truncated: 0.01
  share_random_bytes: 0.01
  share_no_hair: 0.01
  share_nan: 0.01
  share_duplicate: 0.02
  # the style mix (relative weights) and the bang variants (shares; the rest straight);
  # the mix and the scales below: a fit on every real file of ../shared/real-vroid by the
  # steps of benchmarks/realism_fit.py, from an earlier fit (docs/benchmarks.md, realism)
  style_long_straight: 0.017
  style_bob: 0.431
  style_short_spiky: 0.017
  style_ponytail: 0.017
  style_twin_tails: 0.086
  style_side_buns: 0.017
  style_wavy_long: 0.086
  style_hime: 0.086
  style_fringe: 0.052       # only bangs and side locks are cards (the rest of the hair is not)
  style_short_straight: 0.19
  bangs_swept: 0.25
  bangs_parted: 0.25
  bangs_asymmetric: 0.15
  # the grammar's scales (1: as designed)
  head_scale: 1.015
  length_scale: 0.925
  curl_scale: 1.245
  cards_scale: 1.119
  width_scale: 1.053
  spacing_scale: 0.951
  crown_scale: 1.257

extract:
  out: data/extract
  include: hair
  exclude: hairback
  max_vertices: 1000000
  max_faces: 2000000
  max_file_bytes: 536870912
  max_json_bytes: 16777216
  max_nodes: 65536
  max_primitives: 4096
  partition_size: 32
  # hair-only files: a standard VRoid character's extent (real skeletons: 1.65-1.81 m)
  # and where its hair's top centre lies (real skeleton-framed files: z -0.003 to -0.019)
  hair_only_extent: 1.7
  hair_only_top_z: -0.01

license:
  require: []               # e.g. [redistribution, modification]: reject files that do not grant them

merge:
  out: data/merge
  seam_tolerance: 2.0e-06     # file units (glTF: metres); exact copies weld at any value
  max_cell_vertices: 64

split:
  out: data/split

units:
  out: data/units
  min_rings: 3

gates:
  out: data/gates
  min_recall: 0.98
  max_width_thickness: 0.1
  max_points: 6000

standardize:
  out: data/standardize

parameterize:
  out: data/parameterize
  anchor_percentile: 95.0

shards:
  out: data/shards
  metrics: metrics/shards.json
  hairstyles_per_shard: 1024
  row_group_size: 64
  test_size: 10
  val_size: 10
  hash_quantum: 1.0e-04
  train_list: null          # an official data/train_list.json: files whose path holds a listed id train

pointclouds:
  out: data/pointclouds
  n_points: 10000
  seed: 0

stats:
  out: plots/stats
  metrics: metrics/stats.json

report:
  out: data/report

execution:
  scheduler: null
  workers: 0
  memory_limit: 1GiB

train:
  out: data/model
  config: cpu_tiny
  # A demonstration: enough steps to show the path works, not a model that beats a random
  # training hairstyle (the README's "Training for real" trains one). null: the preset's own
  max_steps: 60
  live: dvclive
  clock: data/train_clock   # the run's seconds and tokens/s: no DVC output, so dvc.lock stays put

evaluate:
  out: data/evaluate
  metrics: metrics/evaluate.json
  clock: data/evaluate_clock  # its seconds per hairstyle: no DVC output either
  max_hairstyles: 6
  max_tokens: 8192
  temperature: 0.0
  seed: 0
