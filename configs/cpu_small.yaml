# A short CPU schedule with the paper's structure at a fraction of its cost: 112 px frames
# (7 x 7 patches), 4 local crops of 48 px, a 4096-prototype DINO head (see
# reports/bench/heads.md for why 65536 is too heavy here), 16-cluster SALAD, 4 epochs of 16 steps.
data:
  image_size: [112, 112]
train:
  epochs: 4
  head_epochs: 4
  steps_per_epoch: 16
  batch_ret: 16
  batch_dist: 8
eval:
  batch_size: 64
head:
  salad:
    clusters: 16
    cluster_dim: 32
    token_dim: 128
  crisalad:
    clusters: 16
    cluster_dim: 32
    token_dim: 128
optim:
  warmup_epochs: 1
crops:
  n_global: 1
  n_local: 4
  global_size: 112
  local_size: 48
video:
  clip_len: 4
dino:
  out_dim: 4096
  # a checkpoint's own DINO head (65536 prototypes for DINO and DoRA) is too heavy here: start a
  # small one from scratch instead of refusing the width mismatch
  head_init: fresh
  hidden: 1024
infonce:
  pos_window: 3
