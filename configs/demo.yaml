# `make demo`: off-the-shelf DINO ViT-S/16 (random init when no weights are cached) on the
# procedural world, test blocks of every traversal.
_base_: [datasets/synth.yaml, backbones/dino_vits16.yaml]
name: demo
