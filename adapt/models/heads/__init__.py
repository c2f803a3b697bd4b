"""Aggregation heads: patch tokens (+ CLS) -> one L2-normalised global descriptor.

Every head takes ``(patches, cls, grid)`` with ``patches`` (B, N, C), ``cls`` (B, C) and
``grid`` the (h, w) patch grid (N = h * w), and returns (B, D) unit vectors; ``out_dim(C)``
gives D for a backbone of width C. ``adapt.build.build_head`` maps the config to them.
"""

from adapt.models.heads.pooling import CLSHead, GeMHead, MeanHead

HEADS = {
    "cls": CLSHead,
    "mean": MeanHead,
    "gem": GeMHead,
}
