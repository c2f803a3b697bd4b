"""DINO self-distillation loss (Caron et al., ICCV 2021) and its teacher centring, as pure
functions of tensors; the caller keeps the centre and the temperature schedule."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F


def _views(x: torch.Tensor | Sequence[torch.Tensor], n: int | None) -> list[torch.Tensor]:
    if torch.is_tensor(x):
        if n is None:
            raise ValueError("a stacked tensor of views needs the number of views to split it")
        return list(x.chunk(n))
    return list(x)


def dino_loss(
    student_out: torch.Tensor | Sequence[torch.Tensor],
    teacher_out: torch.Tensor | Sequence[torch.Tensor],
    center: torch.Tensor,
    student_temp: float = 0.1,
    teacher_temp: float = 0.04,
    n_global: int = 2,
    n_student: int | None = None,
    skip_same_view: bool = True,
) -> torch.Tensor:
    """Cross-entropy between the centred, sharpened teacher and the student, averaged over
    every (teacher view, student view) pair and over the batch.

    ``teacher_out`` holds the ``n_global`` teacher views (a list of (B, K) or one stacked
    (n_global * B, K) tensor, views outermost); ``student_out`` likewise holds the student
    views (``n_student`` of them when stacked). With ``skip_same_view`` student view i for
    i < n_global is the same crop as teacher view i and that pair is skipped, as in DINO;
    pass False when the student never sees the teacher's crops (temporal_dino, dora).
    The teacher side carries no gradient.
    """
    teacher = _views(teacher_out, n_global)
    student = _views(student_out, n_student)
    if len(teacher) != n_global:
        raise ValueError(f"expected {n_global} teacher views, got {len(teacher)}")
    log_p = [F.log_softmax(s.float() / student_temp, dim=-1) for s in student]
    total = torch.zeros((), device=center.device)
    terms = 0
    for t, t_out in enumerate(teacher):
        q = F.softmax((t_out.detach().float() - center) / teacher_temp, dim=-1)
        for s, lp in enumerate(log_p):
            if skip_same_view and s == t:
                continue
            total = total + (-q * lp).sum(dim=-1).mean()
            terms += 1
    if terms == 0:
        raise ValueError("no (teacher, student) pair left: every student view is a teacher view")
    return total / terms


@torch.no_grad()
def update_center(center: torch.Tensor, teacher_out: torch.Tensor | Sequence[torch.Tensor], momentum: float = 0.9):
    """EMA of the teacher's mean output, (1, K). Returns the new centre; nothing is modified.

    Under data parallelism pass the mean over all ranks (all-reduce the batch mean first), so
    every rank keeps the same centre.
    """
    t = teacher_out if torch.is_tensor(teacher_out) else torch.cat(list(teacher_out))
    return center * momentum + t.float().mean(dim=0, keepdim=True) * (1 - momentum)
