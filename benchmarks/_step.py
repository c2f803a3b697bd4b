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
from adapt.training.distill import METHODS, MethodSettings
from adapt.training.ema import ema_update
from adapt.training.step import LossParams, retrieval_loss, student_inputs
from adapt.training.student import Student, Teacher, make_optimizer
from adapt.utils.device import autocast


def vpr(device, drop_path: float = 0.0, clusters: int = 64, depth: int = 12) -> VPRModel:
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True, drop_path_rate=drop_path, depth=depth)
    backbone = ViTBackbone(vit)
    return VPRModel(backbone, SALAD(backbone.embed_dim, clusters=clusters, cluster_dim=128, token_dim=256)).to(device)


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
    clusters: int = 64  # SALAD's (the paper's is 256)
    depth: int = 12  # ViT blocks (fewer: the CPU dry runs of gpu_check.py)
    clip_len: int = 0  # >0: each sample is a clip of this many frames, distilled by DoRA
    image: int = 224  # retrieval images (px)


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
    """Forward + backward ~ 3x forward for the student; the teacher only runs forward. DoRA
    (``clip_len``): every frame of a clip is a sample, and the student also sees each global
    crop masked once per tracked object (3); tracking itself is not counted."""
    out, hidden, bottleneck = s.dino
    head = dino_head_flops(hidden=hidden, bottleneck=bottleneck, out_dim=out)
    n = tokens(s.image)

    def vit(t):
        return vit_flops(t, depth=s.depth)

    frames = s.samples * max(1, s.clip_len)
    student_views = list(s.student) if not s.clip_len else [*(px for px in s.teacher for _ in range(3)), *s.student[len(s.teacher) :]]
    student = 2 * s.pairs * (vit(n) + salad_flops(n - 1, clusters=s.clusters)) + frames * sum(vit(tokens(px)) + head for px in student_views)
    teacher = frames * sum(vit(tokens(px)) + head for px in s.teacher)
    return 3 * student + teacher


def make_batch(s: StepShape, gen: torch.Generator | None = None) -> dict:
    def img(n, px):
        return torch.randn(n, 3, px, px, generator=gen)

    def crop(px):  # DoRA's crops are (clips, frames, 3, px, px)
        return img(s.samples * s.clip_len, px).unflatten(0, (s.samples, s.clip_len)) if s.clip_len else img(s.samples, px)

    student = s.student[len(s.teacher) :] if s.clip_len else s.student  # DoRA: the student sees the global crops masked
    batch = {"teacher": [crop(px) for px in s.teacher], "student": [crop(px) for px in student]}
    if s.pairs:
        # frames of one traversal, 10 ids apart: no pair is a near-duplicate, every negative counts
        batch |= {
            "anchor": img(s.pairs, s.image),
            "positive": img(s.pairs, s.image),
            "anchor_traversal": torch.zeros(s.pairs, dtype=torch.long),
            "positive_traversal": torch.zeros(s.pairs, dtype=torch.long),
            "anchor_id": torch.arange(s.pairs) * 10,
            "positive_id": torch.arange(s.pairs) * 10 + 1,
        }
    return batch


def distill_method(s: StepShape):
    """DoRA on clips; image DINO where the student sees the teacher's own crops (a pair
    skipped); else temporal DINO, whose student crops come from the clip's other frames."""
    name = "dora" if s.clip_len else "dino" if s.skip_same_view else "temporal_dino"
    crops = dict(n_global=len(s.teacher), n_local=len(s.student) - len(s.teacher), global_size=s.teacher[0], local_size=s.student[-1])
    return METHODS[name](MethodSettings(**crops, clip_len=max(2, s.clip_len)))


@dataclass
class Step:
    run: Callable[[dict], torch.Tensor]  # one optimiser step on a batch; returns the loss
    student: Student
    teacher: Teacher


def build_step(
    device,
    precision: str,
    s: StepShape,
    prepare: Callable[[Student, Teacher], None] | None = None,
    wrap: Callable[[Student], torch.nn.Module] | None = None,
) -> Step:
    """A fresh student (ViT-S/16, SALAD, DINO head), its teacher and AdamW; ``prepare`` changes
    the pair before the first step (a variant under test), ``wrap`` gives what the step calls
    instead of the student (DistributedDataParallel). fp16 scales the loss with a grad scaler,
    as the training loop does."""
    model = vpr(device, s.drop_path, s.clusters, s.depth)
    student = Student(model.backbone, model.head, DINOHead(384, *s.dino)).to(device).train()
    teacher = Teacher(student).to(device)
    if prepare is not None:
        prepare(student, teacher)
    call = wrap(student) if wrap is not None else student
    optimizer = make_optimizer(student, lr=s.lr)
    scaler = torch.amp.GradScaler(device.type) if precision == "fp16" else None
    center = torch.zeros(1, s.dino[0], device=device)
    params = LossParams()
    method = distill_method(s)

    def run(batch: dict) -> torch.Tensor:
        with autocast(device, precision):
            targets = method.targets(teacher, batch, device)
            out = call(student_inputs(batch, bool(s.pairs), None, targets, device))
            loss = method.loss(out.distill, targets, center, 0.04)
            if s.pairs:
                loss = loss + retrieval_loss(out.descriptors, batch, params)
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(optimizer)
            scaler.update()
        else:
            loss.backward()
            optimizer.step()
        ema_update(teacher, student, 0.996)
        return loss.detach()

    return Step(run, student, teacher)
