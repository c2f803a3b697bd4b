# `make study` on the target world (data/synth, seed 0: in neither the pretraining corpus nor a
# validation world): every regime from the generic ViT-S/16 (`--start dino`: DINO ViT-S/16, as
# `make study` where the hub answers), random init as the contrast row,
# 3 training seeds per cell, 117 test queries per condition (configs/study.yaml). Rows are the
# mean +- std over seeds; ΔR@1 and its p-value pair each row with off-the-shelf generic GeM
# query by query. The schedule is configs/study.yaml's, chosen on configs/grids/study_val.yaml.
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
      adaptation: in-context video (DoRA)
      training: in-context backbone
      aggregation: GeM (baseline)
      overrides: {train.regime: backbone, head.name: gem}
    gem_image:
      features: ViT-S generic + GeM
      adaptation: in-context image (DINO)
      training: in-context backbone (image DINO)
      aggregation: GeM (baseline)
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
      adaptation: in-context video
      training: joint backbone + aggregation
      aggregation: SALAD (joint)
      overrides: {train.regime: joint, head.name: salad}
  seed: {key: seed, values: [0, 1, 2]}
tables:
  table1:
    title: "Study Table I: off-the-shelf vs in-context adaptation (procedural world, 3 seeds)"
    rows: [features, adaptation]
    columns: [dataset]
    baseline: {features: ViT-S generic + GeM, adaptation: none}
  table2:
    title: "Study Table II: aggregation heads, frozen vs joint (procedural world, 3 seeds)"
    rows: [dataset, training, aggregation]
    baseline: {training: off-the-shelf, aggregation: GeM}
plots: {by: [dataset], lines: [aggregation, training]}
