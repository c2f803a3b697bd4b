"""Where the stage loop's DINO centre starts: the centre of the DINO head's checkpoint on a
fresh run (zeros for a new head), the run's own checkpointed centre on a resume."""

from types import SimpleNamespace

import timm
import torch

from adapt.commands import build
from adapt.config import load_config
from adapt.models.dino_head import DINOHead
from adapt.training.checkpoint import load_checkpoint, rng_state, save_checkpoint
from adapt.training.distributed import World
from adapt.training.loop import StageRunner
from adapt.training.student import Teacher

TINY = ["model.backbone=vit_small_patch16_224", "model.depth=2"]
OUT = 16


def dino_checkpoint(path, center: torch.Tensor | None):
    """A DINO training checkpoint as main_dino.py saves it: teacher and student with their
    'head.*' projection heads, and the DINOLoss state holding the centre."""
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    head = DINOHead(384, OUT, 32, 8, norm_last_layer=False)
    model = {f"backbone.{k}": v for k, v in vit.state_dict().items()} | {f"head.{k}": v for k, v in head.state_dict().items()}
    ckpt = {"student": model, "teacher": model, "optimizer": {}, "epoch": 100}
    if center is not None:
        ckpt["dino_loss"] = {"center": center}
    torch.save(ckpt, path)
    return path


def runner(tmp_path, *over):
    cfg = load_config(None, [*TINY, *over])
    model, _ = build.build_model(cfg)
    student = build.build_student(cfg, model, distill=True)
    teacher = Teacher(student)
    settings = SimpleNamespace(method=None, losses=None)  # all that a runner reads before its stages run
    run = SimpleNamespace(
        stages=(),
        settings=settings,
        student=student,
        teacher=teacher,
        data=None,
        planner=None,
        device=torch.device("cpu"),
        precision="fp32",
        world=World(),
        monitor=None,
        monitor_every=0,
    )
    return StageRunner(run, tmp_path, tmp_path / "last.pt")


def test_a_fresh_run_starts_from_its_dino_checkpoint_s_centre(tmp_path):
    center = torch.randn(1, OUT, generator=torch.Generator().manual_seed(1))
    path = dino_checkpoint(tmp_path / "checkpoint.pth", center)
    r = runner(tmp_path, f"model.weights={path}")
    r.init_center()
    torch.testing.assert_close(r.center, center, rtol=0, atol=0)
    assert r.center.data_ptr() != r.student.dino_head.start_center.data_ptr()  # the running centre is the loop's own
    # no centre in the file, or a new head: zeros of the head's width
    r = runner(tmp_path, f"model.weights={dino_checkpoint(tmp_path / 'no_center.pth', None)}")
    r.init_center()
    assert torch.equal(r.center, torch.zeros(1, OUT))
    r = runner(tmp_path, f"model.weights={path}", "dino.head_init=fresh", "dino.out_dim=24", "dino.hidden=16", "dino.bottleneck=8")
    r.init_center()
    assert torch.equal(r.center, torch.zeros(1, 24))


def test_a_resumed_run_takes_its_own_checkpointed_centre(tmp_path):
    path = dino_checkpoint(tmp_path / "checkpoint.pth", torch.ones(1, OUT))
    first = runner(tmp_path, f"model.weights={path}")
    first.init_center()
    own = first.center + torch.arange(OUT, dtype=torch.float32)  # what a few steps made of it
    save_checkpoint(
        tmp_path / "last.pt",
        {
            "student": first.student.state_dict(),
            "teacher": first.teacher.state_dict(),
            "center": own,
            "scaler": None,
            "global_step": 3,
            "elapsed_s": 1.5,
            "rng": rng_state(),
        },
    )
    resumed = runner(tmp_path, f"model.weights={path}")
    resumed.init_center()  # as run() does before it restores
    resumed._restore(load_checkpoint(tmp_path / "last.pt", ("student", "teacher", "center", "rng")))
    torch.testing.assert_close(resumed.center, own, rtol=0, atol=0)
    assert resumed.global_step == 3
