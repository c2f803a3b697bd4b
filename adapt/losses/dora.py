"""DoRA's distillation (Venkataramanan et al., ICLR 2024, "Is ImageNet worth 1 video?") as pure
functions of tensors: objects discovered in the teacher's last-layer attention on a clip's first
frame, made distinct with Sinkhorn-Knopp, tracked through the clip's frames by attending from the
refined object prototypes to each frame's keys; the student's masked frames and local crops are
then distilled frame by frame with the DINO loss.

Shapes: B clips, T frames, h heads, n patch tokens, C = h * head width, k objects.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from adapt.losses.dino import dino_loss


def sinkhorn_knopp(logits: torch.Tensor, iters: int = 30, eps: float = 0.05) -> torch.Tensor:
    """(..., n, k) patch-to-object scores -> (..., n, k) soft assignment of patches to objects.

    The Sinkhorn-Knopp iterations of ``exp(logits / eps)``: each round first gives every object
    (column) the same total mass 1/k, then every patch (row) the mass 1/n; the result is scaled
    by n, so each patch's row sums to 1 and the objects share the patches about equally. Run in
    the log domain: at eps = 0.05 the plain exponentials underflow to an all-zero row (and then
    NaN) as soon as a patch's scores lie 4.4 below the largest one, which unnormalised object
    prototypes reach; the iterates are otherwise the same. Each step renormalises ``log_q``
    itself rather than accumulating log-scalings as ``adapt.models.heads.sinkhorn`` does: at
    eps = 0.05 the scores span about 1000 nats, and adding such scalings back in float32 loses
    the 1e-5 accuracy that each patch's unit row needs.
    """
    if iters < 1 or eps <= 0:
        raise ValueError(f"need iters >= 1 and eps > 0, got {iters} and {eps}")
    n, k = logits.shape[-2:]
    log_q = logits.float() / eps
    for _ in range(iters):
        log_q = log_q - torch.logsumexp(log_q, dim=-2, keepdim=True) - math.log(k)
        log_q = log_q - torch.logsumexp(log_q, dim=-1, keepdim=True) - math.log(n)
    return log_q.exp() * n


def track_objects(
    attention: torch.Tensor,
    queries: torch.Tensor,
    features: torch.Tensor,
    keys: torch.Tensor,
    heads: torch.Tensor,
    iters: int = 30,
    eps: float = 0.05,
) -> torch.Tensor:
    """Binary (B, T, k, n) masks of k objects tracked through each clip's T frames.

    From the first frame: ``attention`` (B, h, n) its CLS-to-patch attention per head,
    ``queries`` (B, n, C) its patch queries, ``features`` (B, n, C) its output patch tokens.
    ``keys`` (B, T, n, C) are every frame's patch keys; ``heads`` (k,) the heads whose
    attention maps seed the k objects.

    Each object's prototype is its head's attention-weighted sum of the patch queries. The
    prototypes are refined to the Sinkhorn-Knopp assignment's weighted sum of the L2-normalised
    patch tokens (so that two heads attending to the same thing still yield distinct objects).
    In every frame, a refined prototype attends over the frame's patch keys (softmax of
    dot products / sqrt(C)); the object's mask holds the patches whose attention exceeds its
    mean, i.e. the uniform 1/n.
    """
    attention, queries, features, keys = attention.float(), queries.float(), features.float(), keys.float()
    prototypes = attention[:, heads] @ queries
    features = F.normalize(features, dim=-1)
    assignment = sinkhorn_knopp(features @ prototypes.transpose(-2, -1), iters, eps)
    refined = assignment.transpose(-2, -1) @ features
    scores = torch.einsum("bkc,btnc->btkn", refined, keys) * keys.shape[-1] ** -0.5
    p = scores.softmax(dim=-1)
    return p > p.mean(dim=-1, keepdim=True)


def mask_images(images: torch.Tensor, masks: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """``images`` (..., 3, H, W) times patch masks (..., n) with n = grid h * w, each patch's
    mask spread over its pixels; broadcasting over the leading dimensions (e.g. images
    (B, T, 1, 3, H, W) and masks (B, T, k, n) give the k masked copies of every frame). A masked
    pixel becomes 0, the dataset mean colour of normalised images."""
    lead = masks.shape[:-1]
    pixels = F.interpolate(masks.reshape(-1, 1, *grid).to(images.dtype), size=images.shape[-2:], mode="nearest")
    return images * pixels.reshape(*lead, 1, *images.shape[-2:])


def dora_loss(
    masked_out: Sequence[torch.Tensor],
    local_out: Sequence[torch.Tensor],
    teacher_out: Sequence[torch.Tensor],
    center: torch.Tensor,
    student_temp: float = 0.1,
    teacher_temp: float = 0.04,
) -> torch.Tensor:
    """DoRA's per-frame loss: half the DINO cross-entropy of the teacher's views against the
    student's masked views, half against its local crops.

    Every argument is a list of views of the same (R, K) rows, one row per (clip, frame): a
    teacher row is paired with the student rows of the same frame only. ``teacher_out`` holds
    the teacher's global crops, ``masked_out`` the student's masked copies of them (every
    object of every global crop), ``local_out`` the local crops of the same frames. Each half
    averages over its (teacher view, student view) pairs and over the rows, which is DoRA's
    average over objects and frames; no student view is a teacher view, so no pair is skipped.
    Without local crops the loss is the masked half alone.
    """
    kw = dict(student_temp=student_temp, teacher_temp=teacher_temp, n_global=len(teacher_out), skip_same_view=False)
    masked = dino_loss(list(masked_out), list(teacher_out), center, **kw)
    if not len(local_out):
        return masked
    return (masked + dino_loss(list(local_out), list(teacher_out), center, **kw)) / 2
