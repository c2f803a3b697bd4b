# Base of `make study` (configs/grids/study*.yaml): the demo's recipe from the generic ViT-S/16
# (configs/demo_train.yaml) on the study's target world (data/study/target: the demo's world,
# seed 0, with the late_afternoon condition beside day, day_offset and night), test blocks of
# at least 100 frames per traversal.
#
# The schedule is what fits 2 hours of the 2-core AMD EPYC (Zen 3, AVX2: fp32, since bf16 is
# emulated there) with 5 seeds for every trained cell: 3 epochs of 16 steps (48 optimiser
# steps; a joint step took 10.9 s here, an in-context GeM step 4.2 s). The previous study ran
# 160 steps, chosen on the validation world where R@1 was flat after step 64; at 160 steps and
# 5 seeds the study would take about 5 hours here. reports/study/val_curves.png shows R@1 on
# the validation world up to twice this schedule (configs/grids/study_val.yaml), so a reader
# sees how far from the flat part 48 steps stop.
_base_: demo_train.yaml
data:
  root: data/study/target
  queries: [day_offset, night, late_afternoon]
  # 300-frame worlds: train 0-149, val 150-179, test 180-299 less the guard (>= 100 queries)
  splits: [0.5, 0.1, 0.4]
train:
  epochs: 3
  head_epochs: 3
  steps_per_epoch: 16
optim:
  warmup_epochs: 1
