"""Aggregation heads: patch tokens (+ CLS) -> one L2-normalised global descriptor.

Every head takes ``(patches, cls, grid)`` with ``patches`` (B, N, C), ``cls`` (B, C) and
``grid`` the (h, w) patch grid (N = h * w), and returns (B, D) unit vectors; ``out_dim()``
gives D, and ``trainable`` says whether the head has parameters an optimiser should see.
``adapt.build.build_head`` maps the config to them.
"""

from adapt.models.heads.crisalad import CriSALAD
from adapt.models.heads.netvlad import NetVLAD
from adapt.models.heads.pooling import CLSHead, GeMHead, MeanHead
from adapt.models.heads.salad import SALAD
from adapt.models.heads.vlad import VLAD

HEADS = {
    "cls": CLSHead,
    "mean": MeanHead,
    "gem": GeMHead,
    "salad": SALAD,
    "crisalad": CriSALAD,
    "netvlad": NetVLAD,
    "vlad": VLAD,
}
