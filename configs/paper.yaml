# The paper's recipe (Sec. IV-B training details): DoRA ViT-S/16 adapted jointly with a
# 256-cluster SALAD head, L = 1.0 InfoNCE + 1.0 distillation, 20 epochs with 10 warm-up,
# AdamW with peak lr 5e-4 * bs / 256 and cosine decay to 1e-6, weight decay 0.04 -> 0.4, EMA
# 0.996 -> 1.0, batches 16 (distillation) and 64 (retrieval), +-3 positives, resize 256 +
# centre crop 224, 1 global + 8 local (112 px) video crops, 40 % held-out test block. The
# distillation "is unchanged from DoRA": train.distill=dora, DoRA's object tracking and
# per-frame loss on 8-frame clips with one global crop box per clip.
# The trainer's defaults already hold most of it; this file states the rest, and the ones a
# reader would look for. Every cell of configs/grids/table1.yaml, table2.yaml and
# gardens_point_day.yaml starts from this file; its rows override only what the paper's row
# says differs (regime, head, +-k window, low-light augmentation).
# Two choices the paper leaves open, made explicit here:
# - bs in 5e-4 * bs / 256 is DINO's (the distillation batch, 16), for every stage and regime
#   (optim.lr_batch), so in-context GeM (backbone) and joint rows differ only in what they train;
# - an epoch is one pass of the distillation pool whenever distillation runs (the retrieval
#   branch cycles through its pairs alongside), else one pass of the retrieval pairs, so the
#   backbone and joint regimes run the same number of distillation steps.
_base_: backbones/dora_vits16.yaml
data:
  image_size: [224, 224]
  crop_ratio: 0.875
  splits: [0.6, 0.0, 0.4]
head:
  name: salad
  salad:
    clusters: 256
  crisalad:
    clusters: 256
train:
  regime: joint
  distill: dora
  epochs: 20
  batch_ret: 64
  batch_dist: 16
  l_ret: 1.0
  l_dist: 1.0
optim:
  warmup_epochs: 10
  lr: 5.0e-4
  lr_batch: 16
  min_lr: 1.0e-6
dino:
  ema_momentum: 0.996
  ema_momentum_end: 1.0
infonce:
  temp: 0.07
  pos_window: 3
crops:
  n_global: 1
  n_local: 8
  local_size: 112
