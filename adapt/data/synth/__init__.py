"""A procedural street, rendered as camera traversals: the default dataset for demos and tests.

``render_route`` writes a world in the generic traversal format; ``render_frame`` renders one
image in memory (what the benchmark times); ``montage`` lays out the same places across
traversals for a visual check. Module map: ``world`` (layout), ``facades``/``props``/
``ground``/``sky`` (textures), ``conditions`` (lighting and presets), ``atlas`` (baking),
``scene`` (per-traversal poses and occluders), ``render`` (ray casting), ``export`` (files).
"""

from adapt.data.synth.conditions import CONDITIONS, TRAVERSALS, Condition, TraversalSpec, traversal_spec
from adapt.data.synth.export import montage, render_route
from adapt.data.synth.render import render_frame
from adapt.data.synth.world import World, WorldParams, build_world

__all__ = [
    "CONDITIONS",
    "TRAVERSALS",
    "Condition",
    "TraversalSpec",
    "World",
    "WorldParams",
    "build_world",
    "montage",
    "render_frame",
    "render_route",
    "traversal_spec",
]
