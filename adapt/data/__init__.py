"""Route data: traversals and routes (``traversal``), how the frames of two traversals correspond
(``correspondence``: index window, metric radius or a dataset's ground truth), the contiguous split
blocks and their guards (``splits``), image files, decoding and the eval transform (``images``;
``decode`` is PIL only, so an export runs with it), GPS to UTM (``geo``), the single-traversal
InfoNCE pair sampler (``sampler``), what a reader read for ``adapt data show`` (``summary``) and
the dataset readers (``formats/``). Layer 1, beside ``adapt.augment`` and ``adapt.synth``: may
import those and ``adapt.utils``, ``adapt.errors``; never the config (it takes plain ``data.*``
values, which ``adapt.commands.build`` reads) nor a layer above."""
