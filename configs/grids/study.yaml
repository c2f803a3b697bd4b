# `make study` on the target world (data/study/target, seed 0: in neither the pretraining
# corpus nor a validation world): every regime from the generic ViT-S/16 (`--start dino`: DINO
# ViT-S/16, as `make study` where the hub answers), random init as the contrast row, 5 training
# seeds per cell, 117 test queries per condition (configs/study.yaml). Rows are the mean +- std
# over seeds; ΔR@1 and its 95 % interval pair each row with off-the-shelf generic GeM query by
# query. Video rows distil with temporal DINO (the teacher sees one frame of a clip, the student
# the others): DoRA's object tracking took 32 s a step here against 4.2 s, beyond the study's
# 2 hours, so no row of the study says DoRA (tests/commands/grid/test_labels.py holds labels to
# their configs).
#   adapt grid configs/grids/study.yaml [--start auto|dino|generic] [--only '*__seed0'] [--dry-run]
base: ../study.yaml
name: study
out_dir: runs/study/target
report_dir: reports/study/target
axes:
  dataset:
    synth: {dataset: procedural world (seed 0)}
  setting:
    gem_random:
      features: ViT-S random init + GeM
      adaptation: none
      training: off-the-shelf (random init)
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem, model.weights: none}
    gem_none:
      features: ViT-S generic + GeM
      adaptation: none
      training: off-the-shelf
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem}
    gem_video:
      features: ViT-S generic + GeM
      adaptation: in-context video (temporal DINO)
      training: in-context backbone (temporal DINO)
      aggregation: GeM (baseline)
      overrides: {train.regime: backbone, head.name: gem, train.distill: temporal_dino}
    gem_image:
      features: ViT-S generic + GeM
      adaptation: in-context image (DINO)
      training: in-context backbone (image DINO)
      aggregation: GeM
      overrides: {train.regime: backbone, head.name: gem, train.distill: dino}
    salad_frozen:
      features: ViT-S generic + SALAD (frozen ViT-S)
      adaptation: in-context video (SALAD only)
      training: frozen backbone, SALAD only
      aggregation: SALAD (frozen)
      overrides: {train.regime: head, head.name: salad}
    crisalad_frozen:
      features: ViT-S generic + CriSALAD (frozen ViT-S)
      adaptation: in-context video (CriSALAD only)
      training: frozen backbone, CriSALAD only
      aggregation: CriSALAD (frozen)
      overrides: {train.regime: head, head.name: crisalad}
    salad_joint:
      features: ViT-S generic aggregated (joint)
      adaptation: in-context video (temporal DINO)
      training: joint backbone (temporal DINO) + aggregation
      aggregation: SALAD (joint)
      overrides: {train.regime: joint, head.name: salad, train.distill: temporal_dino}
  seed: {key: seed, values: [0, 1, 2, 3, 4]}
tables:
  table1:
    title: "Study Table I: off-the-shelf vs in-context adaptation (procedural world, 5 seeds)"
    rows: [features, adaptation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    columns: [dataset]
    baseline: {features: ViT-S generic + GeM, adaptation: none}
  table2:
    title: "Study Table II: aggregation heads, frozen vs joint, against in-context GeM (procedural world, 5 seeds)"
    rows: [dataset, training, aggregation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    # the paper's Table II baseline: GeM on the in-context backbone
    baseline: {training: in-context backbone (temporal DINO), aggregation: GeM (baseline)}
plots: {by: [dataset], lines: [aggregation, training]}
