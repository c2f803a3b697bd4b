import timm
import torch

from adapt.models.backbone import ViTBackbone
from adapt.models.heads import HEADS
from adapt.models.heads.salad import SALAD
from adapt.models.vpr import VPRModel


def _backbone():
    torch.manual_seed(0)
    return ViTBackbone(timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True))


def test_fingerprint_tells_weightless_heads_apart():
    backbone = _backbone()
    # the same weights: CLS and mean pooling have none, yet give different descriptors
    cls, mean = VPRModel(backbone, HEADS["cls"](384)), VPRModel(backbone, HEADS["mean"](384))
    assert cls.state_dict().keys() == mean.state_dict().keys()
    assert cls.fingerprint() != mean.fingerprint()
    assert cls.fingerprint() == VPRModel(backbone, HEADS["cls"](384)).fingerprint()


def test_fingerprint_covers_head_hyperparameters_and_weights():
    backbone = _backbone()
    torch.manual_seed(1)
    a = SALAD(384, clusters=8, cluster_dim=16, token_dim=32)
    b = SALAD(384, clusters=8, cluster_dim=16, token_dim=32, sinkhorn_iters=5)
    b.load_state_dict(a.state_dict())
    fa, fb = VPRModel(backbone, a).fingerprint(), VPRModel(backbone, b).fingerprint()
    assert fa != fb
    with torch.no_grad():
        a.dustbin.add_(1.0)
    assert VPRModel(backbone, a).fingerprint() != fa


def test_fingerprint_tells_crisalad_test_time_rules_apart():
    # the same weights give batch-dependent or per-image descriptors: never one cache entry
    backbone = _backbone()
    kw = dict(clusters=4, cluster_dim=8, token_dim=16, hidden=32, cross_heads=2)
    cross, alone = HEADS["crisalad"](384, **kw), HEADS["crisalad"](384, eval_cross_image=False, **kw)
    alone.load_state_dict(cross.state_dict())
    assert VPRModel(backbone, cross).fingerprint() != VPRModel(backbone, alone).fingerprint()
