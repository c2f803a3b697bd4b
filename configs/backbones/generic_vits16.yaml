# The generic ViT-S/16 made here: DINO self-distillation from random init on the procedural corpus
# (world seeds 1000-1199), by `make pretrain` (adapt pretrain configs/pretrain/generic.yaml); its
# model card experiments/pretrain/generic_vits16.md gives the command, config hash, steps, wall
# time, sha256 and the validation curve. fp16 safetensors in the timm / DINO release layout.
model:
  backbone: vit_small_patch16_224
  weights: experiments/pretrain/generic_vits16.safetensors
