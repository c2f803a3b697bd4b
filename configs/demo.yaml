# `make demo`: the generic ViT-S/16 pretrained here (configs/backbones/generic_vits16.yaml; DINO
# ViT-S/16 with experiments/offtheshelf.py --start dino) off the shelf on the procedural world,
# test blocks of every traversal.
_base_: [datasets/synth.yaml, backbones/generic_vits16.yaml]
