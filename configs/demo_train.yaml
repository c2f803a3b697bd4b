# Base of the demo grid: the procedural world, the generic ViT-S/16 pretrained here
# (configs/backbones/generic_vits16.yaml; model.weights=none for random init), the short CPU schedule.
_base_: [datasets/synth.yaml, backbones/generic_vits16.yaml, cpu_small.yaml]
