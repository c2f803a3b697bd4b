# DINO ViT-S/16 (Caron et al. 2021) through timm; weights from the hub cache when present.
model:
  backbone: vit_small_patch16_224.dino
  weights: auto
