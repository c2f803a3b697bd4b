"""The student (backbone, retrieval head, DINO head), its EMA teacher, and which parts train."""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from adapt.models.vpr import VPRModel


@dataclass(frozen=True)
class StudentInputs:
    """What one optimiser step feeds the student. The retrieval branch gives ``images``
    (anchors then positives) or, on a frozen backbone, their cached ``tokens`` (patches, CLS,
    grid); the distillation branch gives ``views``, called after the retrieval pass: DoRA
    draws the heads it tracks from the global generator there, after the retrieval pass's
    dropout and drop path, as it did when each branch called the student on its own."""

    images: torch.Tensor | None = None
    tokens: tuple[torch.Tensor, torch.Tensor, tuple[int, int]] | None = None
    views: Callable[[], list[torch.Tensor]] | None = None


class StudentOutputs(NamedTuple):
    """A named tuple, not a dataclass: DDP's pytree walk over the outputs (under
    find_unused_parameters or static_graph) sees into named tuples only."""

    descriptors: torch.Tensor | None  # of the retrieval inputs
    distill: list[torch.Tensor] | None  # DINO-head outputs per view


class Student(nn.Module):
    def __init__(self, backbone: nn.Module, head: nn.Module, dino_head: nn.Module | None):
        super().__init__()
        self.backbone = backbone
        self.head = head
        self.dino_head = dino_head
        # parameters a module freezes itself (DINO's fixed weight-norm magnitudes) stay frozen
        self.self_frozen = {n for n, p in self.named_parameters() if not p.requires_grad}
        # set around nn.Module's bookkeeping: as a submodule it would repeat the backbone's and
        # head's weights under new names in state_dict (checkpoints and model.pt)
        object.__setattr__(self, "_vpr", VPRModel(backbone, head))

    def vpr(self) -> VPRModel:
        """Backbone + retrieval head sharing this student's modules (what is evaluated)."""
        return self._vpr

    def forward(self, inputs: StudentInputs) -> StudentOutputs:
        """Everything a step needs from the student in one call: DistributedDataParallel
        averages the gradients of one forward pass per backward."""
        descriptors = None
        if inputs.tokens is not None:
            descriptors = self.head(*inputs.tokens)
        elif inputs.images is not None:
            descriptors = self._vpr(inputs.images)
        distill = self.distill_outputs(inputs.views()) if inputs.views is not None else None
        return StudentOutputs(descriptors, distill)

    def distill_outputs(self, crops: list[torch.Tensor]) -> list[torch.Tensor]:
        """DINO-head outputs per view; views of one resolution go through the ViT together,
        as in DINO's multi-crop wrapper, so the 8 local crops cost one forward pass."""
        outputs: list[torch.Tensor | None] = [None] * len(crops)
        by_size: dict[tuple, list[int]] = {}
        for i, c in enumerate(crops):
            by_size.setdefault(tuple(c.shape[-2:]), []).append(i)
        for idx in by_size.values():
            cls, _, _ = self.backbone(torch.cat([crops[i] for i in idx]))
            for i, out in zip(idx, self.dino_head(cls).chunk(len(idx))):
                outputs[i] = out
        return outputs


class Teacher(nn.Module):
    """EMA copy of the student's backbone and DINO head; never receives gradients, and is
    always in eval mode: the student's drop path (and any dropout) must not make the targets
    random, as DINO's teacher is built without them."""

    def __init__(self, student: Student):
        super().__init__()
        self.backbone = copy.deepcopy(student.backbone)
        self.dino_head = copy.deepcopy(student.dino_head)
        for p in self.parameters():
            p.requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True) -> Teacher:
        return super().train(False)

    @torch.no_grad()
    def forward(self, crops: list[torch.Tensor]) -> list[torch.Tensor]:
        cls, _, _ = self.backbone(torch.cat(crops))
        return list(self.dino_head(cls).chunk(len(crops)))

    @torch.no_grad()
    def track(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """What DoRA's teacher gives per image: DINO-head output (N, K), output patch tokens
        (N, n, C), and the last block's CLS-to-patch attention (N, heads, n), patch queries and
        keys (N, n, C)."""
        cls, patches, _, attention, queries, keys = self.backbone.forward_with_last_attention(images)
        return self.dino_head(cls), patches, attention, queries, keys


def set_trainable(student: Student, backbone: bool, head: bool, dino_head: bool, last_blocks: int = -1) -> list[str]:
    """Freeze everything, then unfreeze the parts a stage trains; returns the trained names.

    ``last_blocks`` > 0 trains only the last N transformer blocks and the final norm, keeping
    the patch embedding and positional embeddings of the pretrained model; 0 trains none of
    the backbone; -1 all of it.
    """
    for p in student.parameters():
        p.requires_grad_(False)
    if backbone:
        vit = student.backbone.vit
        if last_blocks < 0:
            vit.requires_grad_(True)
        elif last_blocks > 0:
            for block in list(vit.blocks)[-last_blocks:]:
                block.requires_grad_(True)
            vit.norm.requires_grad_(True)
    if head:
        student.head.requires_grad_(True)
    if dino_head and student.dino_head is not None:
        student.dino_head.requires_grad_(True)
    for name, p in student.named_parameters():
        if name in student.self_frozen:
            p.requires_grad_(False)
    return [n for n, p in student.named_parameters() if p.requires_grad]


def param_groups(module: nn.Module) -> list[dict]:
    """AdamW groups: weight decay on weight matrices only, none on biases, norms, tokens and
    positional embeddings (DINO's rule: 1-D parameters and names ending in .bias)."""
    decay, no_decay = [], []
    for name, p in module.named_parameters():
        if not p.requires_grad:
            continue
        if p.ndim <= 1 or name.endswith(".bias") or "pos_embed" in name or "token" in name.split(".")[-1]:
            no_decay.append(p)
        else:
            decay.append(p)
    return [{"params": decay, "apply_wd": True}, {"params": no_decay, "apply_wd": False, "weight_decay": 0.0}]


def make_optimizer(module: nn.Module, lr: float = 0.0) -> torch.optim.AdamW:
    """AdamW over ``param_groups``; the training loop sets lr and weight decay every step.
    The fused kernel updates each parameter in one pass instead of a dozen elementwise ops:
    on CPU it steps ViT-S about 5x faster than the foreach implementation."""
    return torch.optim.AdamW(param_groups(module), lr=lr, fused=True)


def evaluated_network(network: str, student, teacher) -> VPRModel:
    """What ``eval.network`` evaluates: the teacher's backbone with the student's head (the
    teacher has no retrieval head), or the student."""
    return VPRModel(teacher.backbone, student.head) if network == "teacher" else student.vpr()
