# DoRA ViT-S/16 (Venkataramanan et al. 2024; alias dora_vits16), pretrained on one long walking
# video. Its checkpoint is not on the timm hub: download it (100 epochs on WT-Venice, linked from
# https://github.com/shashankvkt/DoRA_ICLR24) and put it at model.weights (DINO-style layout with
# teacher/student dicts; the teacher is used); a missing file is an error naming this URL.
# weights_url: https://drive.google.com/file/d/1lkgfwyWWpzG0jKbn8h3zNhZJYxJOjqnN/view?usp=sharing
model:
  backbone: vit_small_patch16_224
  weights: checkpoints/dora_vits16_wt_venice.pth
