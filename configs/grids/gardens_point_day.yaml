# Table II's aggregation settings on the Gardens Point copy in ../shared/data, which holds
# the two day passes only: day_right localised against day_left (not the paper's night_right).
# Every cell starts from the paper's recipe (../paper.yaml), plus Table II's 320 px joint row.
# Needs the DoRA checkpoint named in configs/backbones/dora_vits16.yaml.
#   adapt grid configs/grids/gardens_point_day.yaml [--only '*__seed0'] [--dry-run | --check | --show CELL]
base: ../paper.yaml
name: gardens_point_day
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
      overrides: {head.name: gem, train.regime: backbone, infonce.pos_window: 1}
    salad_frozen:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD (frozen)
      overrides: {head.name: salad, train.regime: two_stage, infonce.pos_window: 1}
    salad_lowlight:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD + low-light aug.
      overrides: {head.name: salad, train.regime: two_stage, lowlight.enabled: true, infonce.pos_window: 1}
    crisalad_frozen:
      training: 1st DoRA, 2nd aggregation
      aggregation: CriSALAD (frozen)
      overrides: {head.name: crisalad, train.regime: two_stage, infonce.pos_window: 1}
    crisalad_lowlight:
      training: 1st DoRA, 2nd aggregation
      aggregation: CriSALAD + aug.
      overrides: {head.name: crisalad, train.regime: two_stage, lowlight.enabled: true, infonce.pos_window: 1}
    salad_window3:
      training: 1st DoRA, 2nd aggregation
      aggregation: SALAD (± 3 window)
      overrides: {head.name: salad, train.regime: two_stage}
    salad_joint:
      training: joint DoRA + aggregation
      aggregation: SALAD (joint)
      overrides: {head.name: salad, train.regime: joint}
    # the joint row at 320 px: n = (320/16)^2 = 400 patches > m = 256 clusters, where SALAD is
    # the reference's SALAD (at 224 px n = 196 < m: see head.salad.few_patches); the
    # paper's crop ratio 0.875 keeps its resize/crop proportion (resize 366, centre crop 320);
    # the distillation crops stay 224/112
    salad_joint_320:
      training: joint DoRA + aggregation
      aggregation: SALAD (joint, 320 px)
      overrides: {head.name: salad, train.regime: joint, data.image_size: [320, 320]}
  seed: {key: seed, values: [0, 1, 2]}
tables:
  table2:
    title: "Table II settings on Gardens Point, day_right against day_left"
    rows: [dataset, training, aggregation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    # each row's R@1 against the in-context GeM, paired over the same queries
    baseline: {aggregation: GeM (baseline)}
plots: {by: [dataset], lines: [aggregation]}
