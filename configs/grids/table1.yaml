# Table I of "In-context adaptation of place recognition through self-supervised learning
# from video": off-the-shelf DINO / DINOv2 / DoRA features with GeM against DoRA adapted on
# the target traversals' video, on four datasets, three seeds each. Every cell starts from
# the paper's recipe (../paper.yaml); a setting overrides only what its row says differs.
# Needs the datasets where configs/datasets/ expects them (data/...) and the DoRA checkpoint
# named in configs/backbones/dora_vits16.yaml; check every cell first with --dry-run.
#   adapt grid configs/grids/table1.yaml [--only 'st_lucia__*'] [--dry-run | --check | --show CELL]
base: ../paper.yaml
name: table1
axes:
  dataset:
    st_lucia: {dataset: UQ St Lucia, configs: [../datasets/st_lucia.yaml]}
    oxford: {dataset: Oxford RobotCar, configs: [../datasets/oxford_robotcar.yaml]}
    gardens: {dataset: QUT Gardens, configs: [../datasets/gardens_point.yaml]}
    places17: {dataset: 17-Places, configs: [../datasets/seventeen_places.yaml]}
  setting:
    dino_gem:
      features: DINO
      adaptation: none
      configs: [../backbones/dino_vits16.yaml]
      overrides: {head.name: gem, train.regime: none}
    dinov2_gem:
      features: DINOv2
      adaptation: none
      configs: [../backbones/dinov2_vits14.yaml]
      overrides: {head.name: gem, train.regime: none}
    dora_gem:
      features: DoRA
      adaptation: none
      configs: [../backbones/dora_vits16.yaml]
      overrides: {head.name: gem, train.regime: none}
    dora_gem_video:
      features: DoRA
      adaptation: in-context video
      configs: [../backbones/dora_vits16.yaml]
      overrides: {head.name: gem, train.regime: backbone, infonce.pos_window: 1}
    # the text's setting 5: SALAD trained on target frames over the generic, frozen DoRA (the
    # paper prints the same numbers as Table II's two-stage "SALAD (frozen)" row)
    dora_salad_frozen:
      features: DoRA + SALAD (frozen DoRA)
      adaptation: in-context video (SALAD only)
      configs: [../backbones/dora_vits16.yaml]
      overrides: {head.name: salad, train.regime: head, infonce.pos_window: 1}
    # ours: DoRA and SALAD co-trained; +-3 positives as in the paper's training details
    dora_salad_joint:
      features: DoRA aggregated (ours)
      adaptation: in-context video
      configs: [../backbones/dora_vits16.yaml]
      overrides: {head.name: salad, train.regime: joint}
  seed: {key: seed, values: [0, 1, 2]}
tables:
  table1:
    title: "Table I: off-the-shelf pretrained features vs in-context (target video) adaptation"
    rows: [features, adaptation]
    # single-frame beside along the route (eval.sequence), and the top-1 precision-recall
    metrics: [R@1, R@5, R@10, seq R@1, AUC-PR, seq AUC-PR]
    columns: [dataset]
    # each row's R@1 against the generic DoRA off the shelf, paired over the same queries
    baseline: {features: DoRA, adaptation: none}
plots: {by: [dataset], lines: [features, adaptation]}
