"""A procedural street, rendered as camera traversals: the default dataset for demos and tests,
and the generic pretraining corpus (``adapt synth``).

``render_route`` writes a world in the generic traversal format; ``render_frame`` renders one
image in memory (what the benchmark times); ``montage`` lays out the same places across
traversals for a visual check; ``render_corpus`` writes the generic pretraining corpus, one
drawn world per seed >= 1000. Module map: ``world`` (layout, ``Variety``), ``facades``/
``families``/``props``/``ground``/``sky`` (textures), ``conditions`` (lighting, weather and
presets), ``atlas`` (baking), ``scene`` (per-traversal poses and occluders), ``render`` (ray
casting), ``export`` (files), ``corpus`` (the pretraining corpus).

Layer 1, beside ``adapt.data`` and ``adapt.augment``: may import those and ``adapt.utils``,
``adapt.errors`` (it needs only ``adapt.utils`` and ``adapt.errors``: numpy and PIL, no torch);
``adapt synth`` in ``adapt.cli`` is its command.
"""

from adapt.synth.conditions import CONDITIONS, TRAVERSALS, Condition, TraversalSpec, traversal_spec
from adapt.synth.corpus import corpus_montage, draw_route, render_corpus
from adapt.synth.export import montage, render_route
from adapt.synth.render import render_frame
from adapt.synth.world import Variety, World, WorldParams, build_world

__all__ = [
    "CONDITIONS",
    "TRAVERSALS",
    "Condition",
    "TraversalSpec",
    "Variety",
    "World",
    "WorldParams",
    "build_world",
    "corpus_montage",
    "draw_route",
    "montage",
    "render_corpus",
    "render_frame",
    "render_route",
    "traversal_spec",
]
