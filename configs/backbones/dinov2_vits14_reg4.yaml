# DINOv2 ViT-S/14 with 4 register tokens (Darcet et al. 2024).
model:
  backbone: vit_small_patch14_reg4_dinov2.lvd142m
  weights: auto
