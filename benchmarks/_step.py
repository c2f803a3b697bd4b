"""One training step as adapt runs it (losses under autocast, backward, fused AdamW, EMA
teacher), built for a given shape of batch, shared by compute.py and pretrain_step.py."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import timm
import torch
from _common import ROOT, dino_head_flops, salad_flops, vit_flops

from adapt.config import load_config
from adapt.models.backbone import ViTBackbone
from adapt.models.dino_head import DINOHead
from adapt.models.heads.salad import SALAD
from adapt.models.vpr import VPRModel
from adapt.training.ema import ema_update
from adapt.training.step import LossParams, distill_loss, distill_targets, retrieval_loss, student_inputs
from adapt.training.student import Student, Teacher, make_optimizer
from adapt.utils.device import autocast


def vpr(device, drop_path: float = 0.0) -> VPRModel:
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True, drop_path_rate=drop_path)
    backbone = ViTBackbone(vit)
    return VPRModel(backbone, SALAD(backbone.embed_dim, clusters=64, cluster_dim=128, token_dim=256)).to(device)


class FusedAttentionBackbone(ViTBackbone):
    """The backbone as it was before ``choose_attention``: the fused SDPA kernel everywhere."""

    def choose_attention(self, device) -> None:
        pass


@dataclass(frozen=True)
class StepShape:
    pairs: int  # InfoNCE anchor/positive pairs at 224 px (0: no retrieval branch)
    samples: int  # distillation samples (images or clips), each seen in every crop below
    teacher: tuple[int, ...]  # crop sizes (px) the EMA teacher sees
    student: tuple[int, ...]  # crop sizes the student sees
    dino: tuple[int, int, int]  # DINO head prototypes, hidden and bottleneck widths
    drop_path: float  # the student ViT's stochastic depth
    skip_same_view: bool  # image DINO: a student global crop is not scored against itself
    lr: float


# the joint step of compute.md: InfoNCE on 16 pairs + DINO on 8 video clips (1 global 224 px
# and 4 local 112 px crops each)
JOINT = StepShape(16, 8, (224,), (224,) + (112,) * 4, (4096, 2048, 256), 0.0, False, 1e-4)


def pretrain_shape(path=ROOT / "configs" / "pretrain" / "generic.yaml") -> StepShape:
    """The multi-crop image-DINO step of the generic pretraining config, read from it (at the
    learning rate's peak; the schedule only changes a scalar)."""
    cfg = load_config(path)
    c, d, o = cfg.crops, cfg.dino, cfg.optim
    globals_ = (c.global_size,) * c.n_global
    return StepShape(
        0,
        cfg.train.batch_dist,
        globals_,
        globals_ + (c.local_size,) * c.n_local,
        (d.out_dim, d.hidden, d.bottleneck),
        cfg.model.drop_path,
        True,
        o.lr * o.lr_batch / 256,  # the schedule's peak, one process
    )


def tokens(px: int, patch: int = 16) -> int:
    return (px // patch) ** 2 + 1


def step_flops(s: StepShape) -> float:
    """Forward + backward ~ 3x forward for the student; the teacher only runs forward."""
    out, hidden, bottleneck = s.dino
    head = dino_head_flops(hidden=hidden, bottleneck=bottleneck, out_dim=out)
    student = 2 * s.pairs * (vit_flops(197) + salad_flops(196)) + s.samples * sum(vit_flops(tokens(px)) + head for px in s.student)
    teacher = s.samples * sum(vit_flops(tokens(px)) + head for px in s.teacher)
    return 3 * student + teacher


def make_batch(s: StepShape, gen: torch.Generator | None = None) -> dict:
    def img(n, px):
        return torch.randn(n, 3, px, px, generator=gen)

    batch = {"teacher": [img(s.samples, px) for px in s.teacher], "student": [img(s.samples, px) for px in s.student]}
    if s.pairs:
        # frames of one traversal, 10 ids apart: no pair is a near-duplicate, every negative counts
        batch |= {
            "anchor": img(s.pairs, 224),
            "positive": img(s.pairs, 224),
            "anchor_traversal": torch.zeros(s.pairs, dtype=torch.long),
            "positive_traversal": torch.zeros(s.pairs, dtype=torch.long),
            "anchor_id": torch.arange(s.pairs) * 10,
            "positive_id": torch.arange(s.pairs) * 10 + 1,
        }
    return batch


@dataclass
class Step:
    run: Callable[[dict], torch.Tensor]  # one optimiser step on a batch; returns the loss
    student: Student
    teacher: Teacher


def build_step(device, precision: str, s: StepShape, prepare: Callable[[Student, Teacher], None] | None = None) -> Step:
    """A fresh student (ViT-S/16, SALAD, DINO head), its teacher and AdamW; ``prepare`` changes
    the pair before the first step (a variant under test)."""
    model = vpr(device, s.drop_path)
    student = Student(model.backbone, model.head, DINOHead(384, *s.dino)).to(device).train()
    teacher = Teacher(student).to(device)
    if prepare is not None:
        prepare(student, teacher)
    optimizer = make_optimizer(student, lr=s.lr)
    center = torch.zeros(1, s.dino[0], device=device)
    params = LossParams(skip_same_view=s.skip_same_view)

    def run(batch: dict) -> torch.Tensor:
        with autocast(device, precision):
            targets = distill_targets(teacher, batch, params, device)
            out = student(student_inputs(batch, bool(s.pairs), None, targets, device))
            loss = distill_loss(out.distill, targets, center, 0.04, params)
            if s.pairs:
                loss = loss + retrieval_loss(out.descriptors, batch, params)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        ema_update(teacher, student, 0.996)
        return loss.detach()

    return Step(run, student, teacher)
