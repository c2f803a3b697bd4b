# `make demo`: the frozen-vs-joint grid on the procedural world, on CPU, in minutes. Every
# regime of the paper runs once with GeM, SALAD and CriSALAD where they apply, from the generic
# ViT-S/16 pretrained here (configs/backbones/generic_vits16.yaml; `--start dino` for DINO ViT-S/16,
# which `make demo` picks where the hub answers: adapt/commands/start.py), on the short schedule of
# configs/cpu_small.yaml, plus the same backbone at random init as a contrast row. day_offset
# and night are localised against the day pass; each row of table1/table2 is one cell (one
# seed: `make study` measures the effects with 3 seeds and their uncertainty).
#   adapt grid configs/grids/demo.yaml [--start auto|dino|generic] [--only '*joint*'] [--dry-run]
base: ../demo_train.yaml
name: demo
axes:
  dataset:
    synth: {dataset: procedural world}
  setting:
    gem_random:
      features: ViT-S + GeM (random init)
      adaptation: none
      training: off-the-shelf (random init)
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem, model.weights: none}
    gem_none:
      features: ViT-S + GeM
      adaptation: none
      training: off-the-shelf
      aggregation: GeM
      overrides: {train.regime: none, head.name: gem}
    gem_video:
      features: ViT-S + GeM
      adaptation: in-context video
      training: in-context backbone
      aggregation: GeM (baseline)
      overrides: {train.regime: backbone, head.name: gem}
    salad_frozen:
      features: ViT-S + SALAD (frozen ViT-S)
      adaptation: in-context video (SALAD only)
      training: frozen backbone, SALAD only
      aggregation: SALAD (frozen)
      overrides: {train.regime: head, head.name: salad}
    salad_lowlight:
      features: ViT-S + SALAD (frozen ViT-S)
      adaptation: in-context video (SALAD only, low-light aug.)
      training: frozen backbone, SALAD only
      aggregation: SALAD + low-light aug.
      overrides: {train.regime: head, head.name: salad, lowlight.enabled: true}
    crisalad_frozen:
      features: ViT-S + CriSALAD (frozen ViT-S)
      adaptation: in-context video (CriSALAD only)
      training: frozen backbone, CriSALAD only
      aggregation: CriSALAD (frozen)
      overrides: {train.regime: head, head.name: crisalad}
    salad_two_stage:
      features: ViT-S + SALAD
      adaptation: in-context video, then SALAD
      training: 1st backbone, 2nd aggregation
      aggregation: SALAD
      overrides: {train.regime: two_stage, head.name: salad}
    crisalad_two_stage:
      features: ViT-S + CriSALAD
      adaptation: in-context video, then CriSALAD
      training: 1st backbone, 2nd aggregation
      aggregation: CriSALAD
      overrides: {train.regime: two_stage, head.name: crisalad}
    salad_joint:
      features: ViT-S aggregated (joint)
      adaptation: in-context video
      training: joint backbone + aggregation
      aggregation: SALAD (joint)
      overrides: {train.regime: joint, head.name: salad}
    crisalad_joint:
      features: ViT-S aggregated with CriSALAD (joint)
      adaptation: in-context video
      training: joint backbone + aggregation
      aggregation: CriSALAD (joint)
      overrides: {train.regime: joint, head.name: crisalad}
tables:
  table1:
    title: "Demo Table I: off-the-shelf vs in-context adaptation (procedural world)"
    rows: [features, adaptation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    columns: [dataset]
    baseline: {features: ViT-S + GeM, adaptation: none}
  table2:
    title: "Demo Table II: aggregation heads, frozen vs two-stage vs joint (procedural world)"
    rows: [dataset, training, aggregation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    baseline: {training: off-the-shelf, aggregation: GeM}
plots: {by: [dataset], lines: [aggregation, training]}
