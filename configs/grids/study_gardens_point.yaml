# `make study` on real frames: Gardens Point Walking (../shared/data), day_right localised
# against day_left, in-context on the train blocks and evaluated on the test blocks (half of
# each traversal each: 97 test queries), from the generic ViT-S/16 (synthetic-to-real
# transfer), 5 seeds, the schedule of configs/study.yaml; random init off the shelf is the
# pretraining check's contrast row. Video rows distil with temporal DINO (see study.yaml).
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
  setting:
    gem_random:
      start: random init
      adaptation: none
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem, model.weights: none}
    gem_none:
      start: generic ViT-S
      adaptation: none
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem}
    gem_video:
      start: generic ViT-S
      adaptation: in-context video (temporal DINO)
      aggregation: GeM
      overrides: {train.regime: backbone, head.name: gem, train.distill: temporal_dino}
    salad_frozen:
      start: generic ViT-S
      adaptation: in-context video (SALAD only)
      aggregation: SALAD (frozen)
      overrides: {train.regime: head, head.name: salad}
    salad_joint:
      start: generic ViT-S
      adaptation: in-context video (temporal DINO)
      aggregation: SALAD (joint)
      overrides: {train.regime: joint, head.name: salad, train.distill: temporal_dino}
  seed: {key: seed, values: [0, 1, 2, 3, 4]}
tables:
  gardens_point:
    title: "Study on Gardens Point (day_right against day_left), from the generic ViT-S/16, 5 seeds"
    rows: [start, adaptation, aggregation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    columns: [dataset]
    baseline: {start: generic ViT-S, adaptation: none}
plots: {by: [dataset], lines: [start, aggregation]}
