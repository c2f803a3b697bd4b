# Base of `make study` (configs/grids/study*.yaml): the demo's recipe from the generic ViT-S/16
# (configs/demo_train.yaml), with test blocks of at least 100 frames per traversal and an
# in-context schedule long enough that its losses flatten. The schedule was chosen on the
# validation world (configs/grids/study_val.yaml, world seed 501, 240 steps), never on the target:
# there the smoothed losses of in-context GeM, frozen SALAD and joint SALAD stop falling by about
# step 150-170, and R@1 is flat (or slowly falling) after step 64 (reports/study/val_*.png).
_base_: demo_train.yaml
data:
  # 300-frame worlds: train 0-149, val 150-179, test 180-299 less the guard (>= 100 queries)
  splits: [0.5, 0.1, 0.4]
train:
  epochs: 10
  head_epochs: 10
  steps_per_epoch: 16
eval:
  # the R@1-against-steps curves of reports/study (each pass is one uncached evaluation)
  monitor_every: 32
optim:
  warmup_epochs: 1
