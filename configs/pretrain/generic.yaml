# The generic starting point of the demo: a ViT-S/16 pretrained from scratch here by image DINO
# (multi-crop self-distillation, no labels, no poses) on every frame of the procedural corpus
# data/pretrain/corpus (world seeds 1000-1199, 120 frames per route), monitored every 40 steps by
# the EMA teacher's R@1 on the validation world data/pretrain/val (seed 500), which is neither
# corpus nor the demo's target. `make pretrain` renders both and runs
#   adapt pretrain configs/pretrain/generic.yaml
# 112 px global and 48 px local crops as in configs/cpu_small.yaml (the demo evaluates at 112 px),
# a fresh 4096-prototype DINO head (reports/bench/heads.md), bf16.
# Budget, measured on this 2-core CPU while it was shared (load average 3.4-5, other engineers'
# tests): the configured step (32 frames, 2 global + 6 local crops, full ViT-S/16, bf16) took
# 13-26 s, about 18 s typical (data augmentation about a third of it); one monitor pass (360
# validation frames, GeM and CLS) 24 s. 12 epochs of 20 steps = 240 steps, 7 monitor passes and
# start-up then take at most ~75 min at that rate; on an idle CPU about half, and train.epochs=24
# doubles the steps within the same budget. 240 x 32 = 7680 samples, a third of the 24000-frame
# corpus. With steps this slow, a checkpoint every 10 steps and a monitor row every 40 (not every
# 200 and 250) keep the resume cheap and the curve readable.
name: generic_vits16
out_dir: runs/pretrain
model:
  backbone: vit_small_patch16_224
  # random init, said explicitly: nothing here is downloaded
  weights: none
data:
  format: generic
  root: data/pretrain/corpus
  # every frame of every corpus traversal trains: the held-out data is another world
  splits: [1.0, 0.0, 0.0]
  image_size: [112, 112]
eval:
  batch_size: 64
train:
  regime: backbone
  distill: dino
  global_crops: 2
  local_crops: 6
  global_size: 112
  local_size: 48
  batch_dist: 32
  # DINO's linear rule with this batch gives a 6e-5 peak, too small to move a random ViT in a
  # few hundred steps; 2e-3 per 256 samples at lr_batch 32 peaks at 2.5e-4, DINO's rule at
  # batch 128 (not tuned: the shared CPU had no room for a sweep on the validation world)
  lr: 2.0e-3
  lr_batch: 32
  min_lr: 1.0e-6
  epochs: 12
  steps_per_epoch: 20
  warmup_epochs: 1
  freeze_last_layer_epochs: 1
  # DINO's 0.996 -> 1 averages over ~250 steps, the whole run: a teacher that slow would still be
  # mostly its random init at the end; 0.98 -> 0.995 forgets the init within the run
  ema_momentum: 0.98
  ema_momentum_end: 0.995
  dino_head: fresh
  dino_out_dim: 4096
  dino_hidden: 1024
  dino_bottleneck: 256
  drop_path: 0.1
  precision: bf16
  # every 10 steps (about 3 min of work) besides the end of every epoch
  checkpoint_every: 10
pretrain:
  val_root: data/pretrain/val
  val_database: day
  val_queries: [day_offset, night]
  monitor_every: 40
  monitor_heads: [gem, cls]
  monitor_size: [112, 112]
  export: experiments/pretrain/generic_vits16.safetensors
  report_dir: reports/pretrain
