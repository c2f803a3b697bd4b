# DoRA ViT-S/16 (Venkataramanan et al. 2024), pretrained on one long walking video. Its
# checkpoint is not on the timm hub: download it and point model.weights at the file
# (DINO-style layout with teacher/student dicts; the teacher is used).
model:
  backbone: vit_small_patch16_224
  weights: checkpoints/dora_vits16_wt_venice.pth
