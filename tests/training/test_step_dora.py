"""The DoRA distillation step against a loop over global crops, clips, frames and objects that
runs the networks one image at a time."""

import pytest
import timm
import torch

from adapt.losses import track_objects
from adapt.models.backbone import ViTBackbone
from adapt.models.dino_head import DINOHead
from adapt.models.heads.pooling import GeMHead
from adapt.training.distill import METHODS, MethodSettings
from adapt.training.student import Student, StudentInputs, Teacher


def tiny_pair():
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    student = Student(ViTBackbone(vit), GeMHead(384), DINOHead(384, 16, 32, 8)).eval()
    teacher = Teacher(student).eval()
    with torch.no_grad():  # a teacher that differs from the student, as after EMA steps
        for p in teacher.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return student, teacher


def ce(t_out, s_out, center, st, tt):
    q = torch.softmax((t_out - center[0]) / tt, -1)
    return -(q * torch.log_softmax(s_out / st, -1)).sum()


@pytest.mark.parametrize("n_global", [1, 2])
def test_dora_step_pairs_every_view_with_the_teacher_view_of_its_frame(n_global):
    student, teacher = tiny_pair()
    b, t, n_local, objects = 2, 3, 2, 2
    batch = {
        "teacher": [torch.randn(b, t, 3, 32, 32) for _ in range(n_global)],
        "student": [torch.randn(b, t, 3, 16, 16) for _ in range(n_local)],
    }
    center = torch.randn(1, 16) * 0.1
    method = METHODS["dora"](MethodSettings(n_global=n_global, n_local=n_local, dora_objects=objects, dora_sinkhorn_iters=5, dora_sinkhorn_eps=0.1))
    torch.manual_seed(7)
    targets = method.targets(teacher, batch, torch.device("cpu"))
    loss = method.loss(student(StudentInputs(views=targets.views)).distill, targets, center, 0.05)
    torch.manual_seed(7)
    heads = torch.randperm(6)[:objects]

    with torch.no_grad():
        t_out = {}
        masks = {}
        for g in range(n_global):
            for c in range(b):
                tracked = [teacher.track(batch["teacher"][g][c, f][None]) for f in range(t)]
                for f in range(t):
                    t_out[g, c, f] = tracked[f][0][0]
                keys = torch.stack([tr[4][0] for tr in tracked])[None]
                first = tracked[0]
                masks[g, c] = track_objects(first[2], first[3], first[1], keys, heads, 5, 0.1)[0]  # (T, k, n)
        total = 0.0
        for c in range(b):
            for f in range(t):
                mask_terms, local_terms = [], []
                for g in range(n_global):
                    for o in range(objects):
                        for g2 in range(n_global):
                            patch = masks[g2, c][f, o].reshape(2, 2).float()
                            image = batch["teacher"][g2][c, f] * patch.repeat_interleave(16, 0).repeat_interleave(16, 1)
                            s = student.distill_outputs([image[None]])[0][0]
                            mask_terms.append(ce(t_out[g, c, f], s, center, 0.1, 0.05))
                    for j in range(n_local):
                        s = student.distill_outputs([batch["student"][j][c, f][None]])[0][0]
                        local_terms.append(ce(t_out[g, c, f], s, center, 0.1, 0.05))
                total += 0.5 * (sum(mask_terms) / len(mask_terms) + sum(local_terms) / len(local_terms))
        want = total / (b * t)
    assert loss.item() == pytest.approx(float(want), rel=1e-4)
    torch.testing.assert_close(targets.mean[0], torch.stack(list(t_out.values())).mean(0), rtol=1e-4, atol=1e-5)
    loss.backward()
    assert student.backbone.vit.blocks[0].attn.qkv.weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in teacher.parameters())
