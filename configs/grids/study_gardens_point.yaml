# `make study` on real frames: Gardens Point Walking (../shared/data), day_right localised
# against day_left, in-context on the train blocks and evaluated on the test blocks (half of
# each traversal each: 97 test queries), from the generic ViT-S/16 (synthetic-to-real transfer)
# and from random init, 3 seeds, the schedule of configs/study.yaml.
#   adapt grid configs/grids/study_gardens_point.yaml [--dry-run]
base: ../study.yaml
name: study_gardens_point
out_dir: runs/study/gardens_point
report_dir: reports/study/gardens_point
overrides:
  data.splits: [0.5, 0.0, 0.5]
axes:
  dataset:
    gardens_day:
      dataset: QUT Gardens (day)
      configs: [../datasets/gardens_point.yaml]
      overrides: {data.root: ../shared/data/gardens_point_walking, data.database: day_left, data.queries: [day_right]}
  init:
    generic: {start: generic ViT-S}
    random: {start: random init, overrides: {model.weights: none}}
  setting:
    gem_none:
      adaptation: none
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem}
    gem_video:
      adaptation: in-context video (DoRA)
      aggregation: GeM
      overrides: {train.regime: backbone, head.name: gem}
    salad_frozen:
      adaptation: in-context video (SALAD only)
      aggregation: SALAD (frozen)
      overrides: {train.regime: head, head.name: salad}
    salad_joint:
      adaptation: in-context video
      aggregation: SALAD (joint)
      overrides: {train.regime: joint, head.name: salad}
  seed: {key: seed, values: [0, 1, 2]}
tables:
  gardens_point:
    title: "Study on Gardens Point (day_right against day_left), generic vs random init, 3 seeds"
    rows: [start, adaptation, aggregation]
    columns: [dataset]
    # each row against off-the-shelf GeM from its own starting point
    baseline: {adaptation: none}
plots: {by: [dataset], lines: [start, aggregation]}
