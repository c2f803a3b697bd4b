"""The student's one forward pass and its VPR model, which parameters train (set_trainable),
their AdamW groups, and the EMA teacher's copy."""

import pytest
import torch

from adapt.models.backbone import ViTBackbone, create_vit
from adapt.models.dino_head import DINOHead
from adapt.models.heads.salad import SALAD
from adapt.training.student import Student, StudentInputs, Teacher, make_optimizer, param_groups, set_trainable

DEPTH = 3
MAGNITUDE = "dino_head.last_layer.parametrizations.weight.original0"


def student(norm_last_layer=True, dino=True):
    torch.manual_seed(0)
    backbone = ViTBackbone(create_vit("vit_small_patch16_224", depth=DEPTH, num_classes=0, dynamic_img_size=True))
    head = SALAD(backbone.embed_dim, clusters=4, cluster_dim=8, token_dim=16, hidden=32)
    dino_head = DINOHead(backbone.embed_dim, out_dim=32, hidden=24, bottleneck=8, norm_last_layer=norm_last_layer) if dino else None
    return Student(backbone, head, dino_head)


def test_vpr_is_built_once_and_adds_no_state_dict_keys():
    s = student()
    model = s.vpr()
    assert s.vpr() is model and model.backbone is s.backbone and model.head is s.head
    # checkpoints and model.pt name every tensor by its part: nothing repeats under another name
    parts = {"backbone": s.backbone, "head": s.head, "dino_head": s.dino_head}
    assert list(s.state_dict()) == [f"{name}.{k}" for name, m in parts.items() for k in m.state_dict()]
    assert [n for n, _ in s.named_modules() if n.count(".") == 0] == ["", "backbone", "head", "dino_head"]


def test_forward_gives_both_branches_outputs_from_one_call():
    s = student().eval()
    images, crops = torch.randn(4, 3, 32, 32), [torch.randn(2, 3, 32, 32), torch.randn(3, 3, 16, 16)]
    calls = []
    s.head.register_forward_hook(lambda *_: calls.append("head"))

    def views():
        calls.append("views")
        return crops

    out = s(StudentInputs(images=images, views=views))
    # DoRA draws its heads inside ``views``: after the retrieval pass's random draws, as before
    assert calls == ["head", "views"]
    # with gradients, as in training (kernels may differ in the last bits without them)
    torch.testing.assert_close(out.descriptors, s.vpr()(images), rtol=0, atol=0)
    for got, want in zip(out.distill, s.distill_outputs(crops), strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    cls, patches, grid = s.backbone(images)
    cached = s(StudentInputs(tokens=(patches, cls, grid)))
    torch.testing.assert_close(cached.descriptors, out.descriptors, rtol=0, atol=0)
    assert cached.distill is None and s(StudentInputs(views=views)).descriptors is None


def naive_trainable(names, backbone, head, dino_head, last_blocks, norm_last_layer):
    """The names a stage trains, picked by name alone."""
    last = {f"backbone.vit.blocks.{i}." for i in range(max(DEPTH - last_blocks, 0), DEPTH)} if last_blocks >= 0 else set()

    def trains(n):
        if n.startswith("backbone."):
            return backbone and (last_blocks < 0 or (last_blocks > 0 and (n.startswith("backbone.vit.norm.") or any(n.startswith(b) for b in last))))
        if n.startswith("head."):
            return head
        return dino_head and not (n == MAGNITUDE and norm_last_layer)

    return [n for n in names if trains(n)]


STAGES = [  # (backbone, head, dino_head, last_blocks)
    (True, True, True, -1),
    (True, False, True, 1),
    (True, True, False, 2),
    (False, True, False, -1),
    (False, False, True, 2),
    (True, True, True, 5),
    (False, False, False, -1),
]


@pytest.mark.parametrize("norm_last_layer", [True, False])
def test_set_trainable_unfreezes_exactly_the_stages_parts(norm_last_layer):
    s = student(norm_last_layer)
    names = [n for n, _ in s.named_parameters()]
    assert s.self_frozen == ({MAGNITUDE} if norm_last_layer else set())
    # one student through every stage in turn: nothing a previous stage unfroze may linger
    for stage in STAGES:
        trained = set_trainable(s, *stage)
        want = naive_trainable(names, *stage, norm_last_layer)
        assert trained == want == [n for n, p in s.named_parameters() if p.requires_grad], stage
    set_trainable(s, True, False, False, 1)
    assert sum(p.numel() for p in s.parameters() if p.requires_grad) == (
        sum(p.numel() for p in s.backbone.vit.blocks[-1].parameters()) + 2 * s.backbone.embed_dim  # final norm
    )


def test_set_trainable_without_a_dino_head():
    s = student(dino=False)
    assert set_trainable(s, False, True, True) == [n for n, _ in s.named_parameters() if n.startswith("head.")]


def naive_no_decay(name, p):
    """DINO's rule: biases and other 1-d (or scalar) parameters; the ViT's tokens and positions."""
    return p.ndim <= 1 or name.endswith(".bias") or name in ("backbone.vit.cls_token", "backbone.vit.pos_embed")


@pytest.mark.parametrize("stage", STAGES[:5])
def test_param_groups_split_every_trainable_parameter_once(stage):
    s = student(norm_last_layer=False)
    set_trainable(s, *stage)
    decay, no_decay = param_groups(s)
    assert decay["apply_wd"] and not no_decay["apply_wd"] and no_decay["weight_decay"] == 0.0
    trainable = [(n, p) for n, p in s.named_parameters() if p.requires_grad]
    assert [id(p) for p in decay["params"]] == [id(p) for n, p in trainable if not naive_no_decay(n, p)]
    assert [id(p) for p in no_decay["params"]] == [id(p) for n, p in trainable if naive_no_decay(n, p)]
    assert all(p.ndim >= 2 for p in decay["params"])


def test_the_optimizer_decays_only_the_decay_group():
    s = student()
    set_trainable(s, True, True, True, 1)
    optimizer = make_optimizer(s, lr=0.1)
    for group in optimizer.param_groups:
        if group["apply_wd"]:
            group["weight_decay"] = 0.5  # as the loop sets it every step
    before = {n: p.detach().clone() for n, p in s.named_parameters()}
    for p in s.parameters():
        p.grad = torch.zeros_like(p) if p.requires_grad else None
    optimizer.step()
    # zero gradients leave only AdamW's decoupled decay: p <- p * (1 - lr * wd)
    for n, p in s.named_parameters():
        decayed = p.requires_grad and not naive_no_decay(n, p)
        torch.testing.assert_close(p.detach(), before[n] * (0.95 if decayed else 1.0), rtol=1e-6, atol=0, msg=n)


def test_the_teacher_is_a_frozen_copy_of_backbone_and_dino_head():
    s = student()
    set_trainable(s, True, True, True)
    teacher = Teacher(s)
    assert {n.split(".")[0] for n, _ in teacher.named_parameters()} == {"backbone", "dino_head"}
    own = {k: v for k, v in s.state_dict().items() if not k.startswith("head.")}
    assert teacher.state_dict().keys() == own.keys()
    assert all(torch.equal(v, own[k]) for k, v in teacher.state_dict().items())
    assert not any(p.requires_grad for p in teacher.parameters())
    assert [n for n, p in s.named_parameters() if not p.requires_grad] == [MAGNITUDE]  # the student keeps training
    # copies, not shared tensors: a student update leaves the teacher as it was
    with torch.no_grad():
        s.backbone.vit.cls_token.add_(1.0)
    assert not torch.equal(teacher.backbone.vit.cls_token, s.backbone.vit.cls_token)
    crops = [torch.randn(2, 3, 32, 32)]
    outputs = teacher(crops)
    s.distill_outputs(crops)[0].sum().backward()
    assert not outputs[0].requires_grad and all(p.grad is None for p in teacher.parameters())
