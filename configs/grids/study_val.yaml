# The validation world of `make study` (world seed 501, 300 frames: neither pretraining corpus,
# pretraining monitor world nor target), on which the study's hard condition (late_afternoon,
# adapt/synth/conditions.py) was chosen and where its schedule is read: the in-context regimes
# on twice the target's schedule with R@1 and loss curves, and the pretraining check (generic
# checkpoint against random init, off the shelf). One seed: it shows a schedule, it reports no
# effect.
#   adapt grid configs/grids/study_val.yaml
base: ../study.yaml
name: study_val
out_dir: runs/study/val
report_dir: reports/study/val
overrides:
  data.root: data/study/val
  # twice the target's schedule, to see where the curves flatten
  train.epochs: 6
  train.head_epochs: 6
  eval.monitor_every: 16
axes:
  dataset:
    val501: {dataset: validation world (seed 501)}
  setting:
    gem_random:
      features: ViT-S random init + GeM
      adaptation: none
      overrides: {train.regime: none, head.name: gem, model.weights: none}
    gem_none:
      features: ViT-S generic + GeM
      adaptation: none
      overrides: {train.regime: none, head.name: gem}
    gem_video:
      features: ViT-S generic + GeM
      adaptation: in-context video (temporal DINO)
      overrides: {train.regime: backbone, head.name: gem, train.distill: temporal_dino}
    salad_frozen:
      features: ViT-S generic + SALAD (frozen ViT-S)
      adaptation: in-context video (SALAD only)
      overrides: {train.regime: head, head.name: salad}
    salad_joint:
      features: ViT-S generic + SALAD (joint)
      adaptation: in-context video (temporal DINO)
      overrides: {train.regime: joint, head.name: salad, train.distill: temporal_dino}
tables:
  validation:
    title: "Study validation world: off-the-shelf and in-context regimes, one seed, 96 steps"
    rows: [features, adaptation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    columns: [dataset]
    baseline: {features: ViT-S generic + GeM, adaptation: none}
plots: {by: [dataset], lines: [features, adaptation]}
