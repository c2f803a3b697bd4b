# DINO ViT-S/16 (Caron et al. 2021) through timm (alias dino_vits16): weights from the hub cache,
# downloaded when the hub answers, else an error. Without the hub, the official release works too:
# weights_url: https://dl.fbaipublicfiles.com/dino/dino_deitsmall16_pretrain/dino_deitsmall16_pretrain.pth
# (model.backbone=vit_small_patch16_224 model.weights=checkpoints/dino_deitsmall16_pretrain.pth)
model:
  backbone: vit_small_patch16_224.dino
  weights: auto
