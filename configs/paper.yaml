# The paper's recipe (Sec. IV-B training details): DoRA ViT-S/16 adapted jointly with a
# 256-cluster SALAD head, L = 1.0 InfoNCE + 1.0 distillation, 20 epochs with 10 warm-up, AdamW
# with peak lr 5e-4 * batch / 256 and cosine decay to 1e-6, weight decay 0.04 -> 0.4, EMA
# 0.996 -> 1.0, batches 16 (distillation) and 64 (retrieval), +-3 positives, resize 256 +
# centre crop 224, 1 global + 8 local (112 px) video crops, 40 % held-out test block. The
# distillation "is unchanged from DoRA": train.distill=dora, DoRA's object tracking and
# per-frame loss on 8-frame clips with one global crop box per clip.
# The trainer's defaults already hold most of it; this file states the rest.
_base_: backbones/dora_vits16.yaml
data:
  image_size: [224, 224]
  crop_ratio: 0.875
  splits: [0.6, 0.0, 0.4]
head:
  name: salad
  clusters: 256
train:
  regime: joint
  distill: dora
  global_crops: 1
  local_crops: 8
  pos_window: 3
