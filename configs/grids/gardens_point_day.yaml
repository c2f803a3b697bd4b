# Table II's aggregation settings on the Gardens Point copy in ../shared/data, which holds
# the two day passes only: day_right localised against day_left (not the paper's night_right).
# Needs the DoRA checkpoint named in configs/backbones/dora_vits16.yaml.
#   adapt grid configs/grids/gardens_point_day.yaml [--only '*__seed0'] [--dry-run]
base: ../backbones/dora_vits16.yaml
name: gardens_point_day
overrides:
  head.clusters: 256  # the paper's SALAD/CriSALAD size
  data.splits: [0.6, 0.0, 0.4]  # the paper holds out the last 40 % of every traversal
axes:
  dataset:
    gardens_day:
      dataset: QUT Gardens (day)
      configs: [../datasets/gardens_point.yaml]
      overrides: {data.root: ../shared/data/gardens_point_walking, data.database: day_left, data.queries: [day_right]}
  # +-1 positives except the "+-3 window" row and joint training, which the paper trains at +-3
  aggregation:
    # GeM has no head to train: the baseline is the in-context backbone itself (the paper
    # prints the same numbers as Table I's "DoRA in-context video" row)
    gem:
      training: 1st DoRA, 2nd aggregation
      aggregation: GeM (baseline)
      overrides: {head.name: gem, train.regime: backbone, train.distill: dora, train.lowlight_aug: false, train.pos_window: 1}
    salad_frozen:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD (frozen)
      overrides: {head.name: salad, train.regime: two_stage, train.distill: dora, train.lowlight_aug: false, train.pos_window: 1}
    salad_lowlight:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD + low-light aug.
      overrides: {head.name: salad, train.regime: two_stage, train.distill: dora, train.lowlight_aug: true, train.pos_window: 1}
    crisalad_frozen:
      training: 1st DoRA, 2nd aggregation
      aggregation: CriSALAD (frozen)
      overrides: {head.name: crisalad, train.regime: two_stage, train.distill: dora, train.lowlight_aug: false, train.pos_window: 1}
    crisalad_lowlight:
      training: 1st DoRA, 2nd aggregation
      aggregation: CriSALAD + aug.
      overrides: {head.name: crisalad, train.regime: two_stage, train.distill: dora, train.lowlight_aug: true, train.pos_window: 1}
    salad_window3:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD (± 3 window)
      overrides: {head.name: salad, train.regime: two_stage, train.distill: dora, train.lowlight_aug: false, train.pos_window: 3}
    salad_joint:
      training: joint DoRA + aggregation
      aggregation: SALAD (joint)
      overrides: {head.name: salad, train.regime: joint, train.distill: dora, train.lowlight_aug: false, train.pos_window: 3}
  seed: {key: seed, values: [0, 1, 2]}
tables:
  table2:
    title: "Table II settings on Gardens Point, day_right against day_left"
    rows: [dataset, training, aggregation]
plots: {by: [dataset], lines: [aggregation]}
