"""Student and EMA teacher: the teacher never drops paths, the student does in train mode."""

import torch

from adapt.commands.build import build_backbone, build_dino_head
from adapt.config import load_config
from adapt.models.heads.pooling import GeMHead
from adapt.training.student import Student, Teacher


def student_and_teacher(*extra):
    cfg = load_config(
        None, ["model.backbone=vit_small_patch16_224", "model.depth=2", "model.weights=none", "dino.out_dim=16", "dino.hidden=32", "dino.bottleneck=8", *extra]
    )
    backbone, _ = build_backbone(cfg.model, cfg.model.drop_path)
    student = Student(backbone, GeMHead(backbone.embed_dim), build_dino_head(cfg.dino, cfg.model, backbone.embed_dim))
    return student, Teacher(student)


def test_teacher_is_deterministic_while_the_student_drops_paths():
    torch.manual_seed(0)
    student, teacher = student_and_teacher("model.drop_path=0.5")
    assert any(type(m).__name__ == "DropPath" for m in student.backbone.modules())
    crops = [torch.randn(4, 3, 32, 32)]
    student.train()
    teacher.train()  # what a loop calling .train() on everything would do: no effect
    assert not teacher.training and not any(m.training for m in teacher.modules())
    first, second = teacher(crops)[0], teacher(crops)[0]
    torch.testing.assert_close(first, second, rtol=0, atol=0)
    a, b = student.distill_outputs(crops)[0], student.distill_outputs(crops)[0]
    assert not torch.allclose(a, b)
    # in eval mode the student is the same function as its (still identical) teacher
    student.eval()
    torch.testing.assert_close(student.distill_outputs(crops)[0], first)


def test_no_drop_path_at_zero():
    student, _ = student_and_teacher("model.drop_path=0.0")
    assert not any(type(m).__name__ == "DropPath" for m in student.backbone.modules())
