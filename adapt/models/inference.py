"""How a network runs at inference: ``inference_forward`` gives ``images -> descriptors`` under
``torch.no_grad`` (a bf16 copy of the backbone under bf16, optionally through torch.compile),
and ``CompileCache`` keeps the one compiled backbone an extraction reuses. Evaluation
(``adapt.evaluation.extract``) and the adapted model (``adapt.models.adapted``) both run
their networks through it."""

from __future__ import annotations

import copy
import logging

import torch

from adapt.utils.device import autocast

log = logging.getLogger(__name__)


class CompileCache:
    """The one compiled backbone an ``ExtractOptions`` keeps for the traversals it extracts:
    freezing makes its weights constants of the graph, so it is valid only for the weights
    fingerprint, device and precision (the key) it was compiled for."""

    def __init__(self):
        self.key: tuple | None = None
        self.module: torch.nn.Module | None = None

    def backbone(self, key: tuple, make_backbone) -> torch.nn.Module:
        """The graph compiled for ``key``; ``make_backbone()`` builds the module only on a miss."""
        if key != self.key:
            log.info("torch.compile of the backbone (inductor, weight freezing): the first batch compiles")
            self.key, self.module = None, None  # the old graph goes before the new one compiles
            self.module = torch.compile(make_backbone(), dynamic=False, options={"freezing": True})
            self.key = key
        return self.module


def inference_forward(
    model: torch.nn.Module,
    device: torch.device,
    precision: str,
    compile: bool = False,
    fingerprint: str | None = None,
    cache: CompileCache | None = None,
    static_batch: int | None = None,
):
    """``images -> descriptors`` as evaluation runs them, under ``torch.no_grad``.

    Under bf16 the backbone runs on a bf16 copy of its weights rather than under autocast:
    autocast re-casts every activation around each LayerNorm and Linear, about a fifth of a
    ViT-S forward on CPU (reports/bench/compute.md). The head stays in its own precision
    under autocast, so Sinkhorn and VLAD assignments keep their fp32 arithmetic.

    ``compile`` runs the backbone through torch.compile with weight freezing, which prepacks
    the weights for oneDNN and fuses bias, GELU and the residual adds into the GEMMs, after
    5-15 s of compilation. On the 2-core AMX build machine it was 1.1-1.4x eager bf16 under
    glibc's default malloc but 0.93-1.17x once ``keep_freed_memory`` removed the page faults
    (reports/bench/compute.md), so it is off by default; the GPU figure is not measured yet.
    The compiled graph is reused for every traversal of these weights that passes the same
    ``cache`` (an ``adapt.evaluation.extract.ExtractOptions``' own); without one it is compiled for this call. With
    ``static_batch`` it has that one batch shape: a shorter batch is padded with black images
    for the backbone and cut back before the head, so no padding joins a head's attention
    across the batch (``adapt.evaluation.extract.batch_dependent``).
    """
    if not hasattr(model, "backbone") or (precision != "bf16" and not compile):

        def forward(images):
            with autocast(device, precision):
                return model(images)

        return forward
    dtype = torch.bfloat16 if precision == "bf16" else None

    def inference_copy():
        return copy.deepcopy(model.backbone).to(device=device, dtype=dtype)

    if compile:
        key = (fingerprint or model.fingerprint(), str(device), precision)
        backbone = (cache or CompileCache()).backbone(key, inference_copy)
    else:
        backbone = inference_copy()

    def forward(images):
        n = len(images)
        if compile and static_batch and n < static_batch:
            images = torch.cat([images, images.new_zeros(static_batch - n, *images.shape[1:])])
        if dtype is None:
            with autocast(device, precision):
                cls, patches, grid = backbone(images)
        else:
            cls, patches, grid = backbone(images.to(dtype))
        with autocast(device, precision):
            return model.head(patches[:n].float(), cls[:n].float(), grid)

    return forward
