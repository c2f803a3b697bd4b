# The generic starting point of the demo: a ViT-S/16 pretrained from scratch here by image DINO
# (multi-crop self-distillation, no labels, no poses) on every frame of the procedural corpus
# data/pretrain/corpus (world seeds 1000-1199, 120 frames per route, rendered at 224 px like the
# demo's world), monitored every 250 steps by the EMA teacher's R@1 on the validation world
# data/pretrain/val (seed 500, rendered as the demo's world is), which is neither corpus nor the
# demo's target. `make pretrain` renders both and runs
#   adapt pretrain configs/pretrain/generic.yaml
# 112 px global and 48 px local crops as in configs/cpu_small.yaml (the demo evaluates at 112 px),
# a fresh 4096-prototype DINO head (reports/bench/heads.md), bf16.
# Why 224 px frames: the first run trained on a corpus rendered at 112 px (half the texture
# density). On a validation world rendered the same way its GeM R@1 (day_offset, 3.5 m) rose from
# 0.383 to 0.533, but on the demo's 224 px world, downsampled to 112 px, it fell from 0.754 to
# 0.596 (test block): the features had learned the small renders' texture statistics.
# Budget, measured with this config on a 2-corpus-route sample (ViT-S/16 at full width, 32 frames
# x (2 global + 6 local crops) per step, bf16): 1.8-2.0 s per step with the CPU otherwise nearly
# idle (load average 2.3 with the measurement itself; data 0.5 s, forward 0.7 s, backward 0.75 s),
# +1 s on steps that write a checkpoint; one monitor pass (360 validation frames, GeM and CLS)
# 2.4-3.0 s. 7 epochs of 200 steps = 1400 steps (44,800 samples: 1.3 passes over the 34,920-frame
# corpus of 200 routes, 291 traversals) then take ~50-60 min. While other jobs shared both cores
# (load average 3.5-5) the same step took 13-26 s: launch it on an otherwise idle machine (it
# resumes where it stopped).
# the procedural world's correspondence (datasets/synth.yaml: within 3.5 m), so the monitor counts
# a retrieval correct as the demo's tables do (the generic reader's default radius is 25 m)
_base_: ../datasets/synth.yaml
name: generic_vits16
out_dir: runs/pretrain
model:
  backbone: vit_small_patch16_224
  # random init, said explicitly: nothing here is downloaded
  weights: none
  drop_path: 0.1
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
  batch_dist: 32
  epochs: 7
  steps_per_epoch: 200
  # every 100 steps (about 4 min of work) besides the end of every epoch
  checkpoint_every: 100
pretrain:
  val_root: data/pretrain/val
  val_database: day
  val_queries: [day_offset, night]
  monitor_every: 250
  monitor_heads: [gem, cls]
  monitor_size: [112, 112]
  export: experiments/pretrain/generic_vits16.safetensors
  report_dir: reports/pretrain
crops:
  n_global: 2
  n_local: 6
  global_size: 112
  local_size: 48
optim:
  # DINO's linear rule with this batch gives a 6e-5 peak, too small to move a random ViT in a
  # couple of thousand steps; 2e-3 per 256 samples at lr_batch 32 peaks at 2.5e-4, DINO's rule at
  # batch 128 (not tuned: the shared CPU had no room for a sweep on the validation world)
  lr: 2.0e-3
  lr_batch: 32
  min_lr: 1.0e-6
  warmup_epochs: 1
dino:
  freeze_last_layer_epochs: 1
  head_init: fresh
  out_dim: 4096
  hidden: 1024
  bottleneck: 256
runtime:
  # bf16 where the CPU or GPU multiplies it natively (the committed checkpoint was pretrained
  # on Intel AMX, where auto is bf16), fp32 on CPUs that only emulate it (adapt.utils.device)
  precision: auto
