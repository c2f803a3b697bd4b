# DINOv2 ViT-S/14 (Oquab et al. 2023; alias dinov2_vits14); 224 px gives a 16 x 16 patch grid.
# Weights from the hub cache, downloaded when the hub answers, else an error. The official release:
# weights_url: https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/dinov2_vits14_pretrain.pth
# (model.backbone=vit_small_patch14_dinov2 model.weights=checkpoints/dinov2_vits14_pretrain.pth)
model:
  backbone: vit_small_patch14_dinov2.lvd142m
  weights: auto
