# DINOv2 ViT-S/14 (Oquab et al. 2023); 224 px gives a 16 x 16 patch grid.
model:
  backbone: vit_small_patch14_dinov2.lvd142m
  weights: auto
