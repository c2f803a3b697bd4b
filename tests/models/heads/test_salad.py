import math

import numpy as np
import pytest
import timm
import torch

from adapt.models.backbone import ViTBackbone
from adapt.models.heads.salad import SALAD, salad_log_marginals


def tiny(dim=16, clusters=6, **kw):
    kw = dict(cluster_dim=5, token_dim=7, hidden=24, dropout=0.0) | kw
    return SALAD(dim, clusters=clusters, **kw).eval()


def naive_bin_masses(n, m, mode, floor=1e-3, min_share=0.36):
    """The marginals spelled out: SALAD's (one patch per cluster, the excess n - m to the
    dustbin) when n > m, else the dustbin's floor or its fixed share of the n units."""
    if n > m:
        return [1.0] * m + [float(n - m)]
    dustbin = floor if mode == "floor" else min_share * n
    return [(n - dustbin) / m] * m + [dustbin]


def naive_salad(head, patches, cls, floor=1e-3):
    """Loops over patches and clusters in float64: scores with a dustbin column, exp-space
    Sinkhorn with rows = clusters + dustbin and columns = patches, then per-cluster sums."""
    with torch.no_grad():
        s = head.score(patches).double().numpy()
        f = head.local(patches).double().numpy()
        t = head.token(cls).double().numpy()
    dust = float(head.dustbin.detach())
    b_, n, m = s.shape
    out = []
    for b in range(b_):
        g = np.empty((m + 1, n))
        for k in range(m + 1):
            for i in range(n):
                g[k, i] = math.exp((s[b, i, k] if k < m else dust) / head.sinkhorn_reg)
        rows = naive_bin_masses(n, m, head.few_patches, floor, head.dustbin_min_share)
        u, v = np.ones(m + 1), np.ones(n)
        for _ in range(head.sinkhorn_iters):
            for k in range(m + 1):
                u[k] = rows[k] / sum(g[k, i] * v[i] for i in range(n))
            for i in range(n):
                v[i] = 1.0 / sum(u[k] * g[k, i] for k in range(m + 1))
        desc = [t[b] / np.linalg.norm(t[b])]
        for k in range(m):
            vk = sum(u[k] * g[k, i] * v[i] * f[b, i] for i in range(n))
            desc.append(vk / np.linalg.norm(vk))
        desc = np.concatenate(desc)
        out.append(desc / np.linalg.norm(desc))
    return np.stack(out)


@pytest.mark.parametrize("mode", ["floor", "proportional"])
@pytest.mark.parametrize("n, m", [(10, 6), (4, 6), (6, 6)])
def test_matches_naive_loops(n, m, mode):
    torch.manual_seed(0)
    head = tiny(clusters=m, few_patches=mode)
    with torch.no_grad():
        head.dustbin.fill_(0.4)
    patches, cls = torch.randn(2, n, 16), torch.randn(2, 16)
    out = head(patches, cls, (1, n))
    np.testing.assert_allclose(out.detach().double().numpy(), naive_salad(head, patches, cls), atol=2e-6)


@pytest.mark.parametrize("clusters, expected", [(64, 64 * 128 + 256), (256, 256 * 128 + 256)])
def test_output_size_and_unit_norm(clusters, expected):
    head = SALAD(384, clusters=clusters).eval()
    assert head.out_dim() == expected
    out = head(torch.randn(2, 196, 384), torch.randn(2, 384), (14, 14))
    assert out.shape == (2, expected)
    torch.testing.assert_close(out.norm(dim=-1), torch.ones(2))


def test_fewer_patches_than_clusters_is_sound():
    torch.manual_seed(0)
    head = SALAD(32, clusters=64, cluster_dim=8, token_dim=16, hidden=32, sinkhorn_iters=200).eval()
    out, plan = head(torch.randn(3, 4, 32), torch.randn(3, 32), (2, 2), return_plan=True)
    assert torch.isfinite(out).all() and plan.shape == (3, 4, 65)
    torch.testing.assert_close(plan.sum(-1), torch.ones(3, 4))  # every patch fully placed
    torch.testing.assert_close(plan.sum(1)[:, :64], torch.full((3, 64), (4 - 1e-3) / 64), atol=1e-5, rtol=0)
    torch.testing.assert_close(plan.sum(1)[:, 64], torch.full((3,), 1e-3), atol=1e-5, rtol=0)


def test_marginals_equal_the_reference_when_patches_outnumber_clusters():
    n, m = 196, 64
    log_bins, log_patches = salad_log_marginals(n, m, 1e-3)
    # the public SALAD code: every mass over n + m, the dustbin n - m of them, plan rescaled
    # by n + m afterwards; the same plan as unit masses per patch and per cluster
    norm = -math.log(n + m)
    ref_bins = torch.full((m + 1,), norm)
    ref_bins[-1] += math.log(n - m)
    torch.testing.assert_close(log_bins, ref_bins - norm)
    torch.testing.assert_close(log_patches, torch.zeros(n))


def test_plan_rows_sum_to_one_with_default_iterations():
    head = tiny()
    _, plan = head(torch.randn(2, 9, 16), torch.randn(2, 16), (3, 3), return_plan=True)
    torch.testing.assert_close(plan.sum(-1), torch.ones(2, 9))
    assert (plan >= 0).all()


def test_bf16_autocast_close_to_fp32():
    torch.manual_seed(0)
    head = tiny(dim=32, clusters=8)
    x, c = torch.randn(2, 12, 32), torch.randn(2, 32)
    ref = head(x, c, (3, 4))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = head(x, c, (3, 4))
    assert low.dtype == torch.float32 and (low * ref).sum(-1).min() > 0.99


def test_gradients_reach_trainable_backbone_blocks_only():
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True, depth=2)
    backbone = ViTBackbone(vit)
    for p in backbone.blocks[0].parameters():
        p.requires_grad_(False)
    head = SALAD(backbone.embed_dim, clusters=8, cluster_dim=4, token_dim=8, hidden=16).train()
    cls, patches, grid = backbone(torch.randn(2, 3, 32, 32))
    desc = head(patches, cls, grid)
    (desc @ torch.randn(desc.shape[1])).sum().backward()
    assert all(p.grad is None for p in backbone.blocks[0].parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in backbone.blocks[1].parameters())
    assert head.dustbin.grad is not None and head.score[0].weight.grad.abs().sum() > 0


def test_rejects_bad_dustbin_floor():
    with pytest.raises(ValueError, match="dustbin_floor"):
        salad_log_marginals(4, 8, 0.0)


@pytest.mark.parametrize("mode", ["floor", "proportional"])
@pytest.mark.parametrize("n, m", [(400, 256), (7, 6), (256, 256), (196, 256), (1, 64)])
def test_marginals_against_naive_masses(n, m, mode):
    log_bins, log_patches = salad_log_marginals(n, m, 1e-3, mode, 0.36)
    want = naive_bin_masses(n, m, mode)
    np.testing.assert_allclose(log_bins.exp().double().numpy(), want, rtol=1e-5)
    assert math.isclose(sum(want), n) and torch.equal(log_patches, torch.zeros(n))
    if n <= m and mode == "proportional":
        assert math.isclose(want[-1] / n, 0.36)


def test_modes_agree_with_the_reference_when_patches_outnumber_clusters():
    for n, m in [(400, 256), (257, 256), (529, 64)]:
        floor, proportional = salad_log_marginals(n, m, 1e-3, "floor"), salad_log_marginals(n, m, 1e-3, "proportional")
        torch.testing.assert_close(floor[0], proportional[0], rtol=0, atol=0)
        torch.testing.assert_close(floor[0].exp(), torch.tensor([1.0] * m + [n - m]))


@pytest.mark.parametrize("mode", ["floor", "proportional"])
@pytest.mark.parametrize("n, m", [(12, 8), (8, 8), (5, 8)])
def test_plan_sums_match_the_marginals(n, m, mode):
    torch.manual_seed(1)
    head = tiny(clusters=m, few_patches=mode, sinkhorn_iters=300)
    _, plan = head(torch.randn(2, n, 16), torch.randn(2, 16), (1, n), return_plan=True)
    # each patch places its unit mass (rows), each bin receives its naive mass (columns)
    torch.testing.assert_close(plan.sum(-1), torch.ones(2, n))
    want = torch.tensor(naive_bin_masses(n, m, mode)).expand(2, m + 1)
    torch.testing.assert_close(plan.sum(1), want, atol=1e-4, rtol=0)


def test_build_warns_naming_n_and_m(caplog):
    from adapt.commands.build import build_head, build_model
    from adapt.config import load_config

    base = ["head.name=salad", "head.salad.clusters=256", "model.backbone=vit_small_patch16_224", "model.depth=2", "model.weights=none"]
    with caplog.at_level("WARNING", logger="adapt.commands.build"):
        build_model(load_config(None, base))
    assert "n = 196 patches per image <= m = 256 clusters" in caplog.text
    assert "head.salad.few_patches=floor" in caplog.text and "no dustbin" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="adapt.commands.build"):
        build_head(load_config(None, [*base, "head.salad.few_patches=proportional"]).head, 384, patches=196)
    assert "n = 196 patches per image <= m = 256 clusters" in caplog.text and "keeps 36% of the mass (70.6 patches)" in caplog.text
    caplog.clear()
    # 320 px: 400 patches, SALAD is the reference's and nothing is said
    with caplog.at_level("WARNING", logger="adapt.commands.build"):
        model, _ = build_model(load_config(None, [*base, "data.image_size=[320,320]"]))
    assert "SALAD" not in caplog.text and model.head.clusters == 256


def test_rejects_bad_few_patch_settings():
    with pytest.raises(ValueError, match="few_patches"):
        salad_log_marginals(4, 8, 1e-3, "none")
    with pytest.raises(ValueError, match="min_share"):
        salad_log_marginals(4, 8, 1e-3, "proportional", 1.0)
