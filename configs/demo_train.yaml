# Base of the demo grid: the procedural world, DINO ViT-S/16 (random init without cached
# weights), the short CPU schedule.
_base_: [datasets/synth.yaml, backbones/dino_vits16.yaml, cpu_small.yaml]
