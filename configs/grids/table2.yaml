# Table II of "In-context adaptation of place recognition through self-supervised learning
# from video": aggregation heads on the in-context DoRA, trained in two stages (DoRA first,
# then the head on the frozen adapted DoRA) or jointly, on four datasets, three seeds each,
# plus a joint row at 320 px that the paper does not have. Every cell starts from the paper's
# recipe (../paper.yaml); a setting overrides only what its row says differs.
# Needs the datasets where configs/datasets/ expects them (data/...) and the DoRA checkpoint
# named in configs/backbones/dora_vits16.yaml; check every cell first with --dry-run.
#   adapt grid configs/grids/table2.yaml [--only '*__salad_*'] [--dry-run | --check | --show CELL]
base: ../paper.yaml
name: table2
axes:
  dataset:
    st_lucia: {dataset: UQ St Lucia, configs: [../datasets/st_lucia.yaml]}
    gardens: {dataset: QUT Gardens, configs: [../datasets/gardens_point.yaml]}
    oxford: {dataset: Oxford RobotCar, configs: [../datasets/oxford_robotcar.yaml]}
    places17: {dataset: 17-Places, configs: [../datasets/seventeen_places.yaml]}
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
    title: "Table II: SALAD/CriSALAD variants with frozen DoRA and joint DoRA+SALAD"
    rows: [dataset, training, aggregation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    # each row's R@1 against the in-context GeM of its dataset, paired over the same queries
    baseline: {aggregation: GeM (baseline)}
plots: {by: [dataset], lines: [aggregation]}
