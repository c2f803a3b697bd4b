import copy

import pytest
import timm
import torch

from adapt.models.backbone import PatchConv, ViTBackbone


@pytest.mark.parametrize(
    "name, size, grid, prefix",
    [
        ("vit_small_patch16_224", (32, 48), (2, 3), 1),
        ("vit_small_patch14_dinov2", (28, 42), (2, 3), 1),
        ("vit_small_patch14_reg4_dinov2", (56, 28), (4, 2), 5),
    ],
)
def test_cls_and_patch_grid_at_any_size(name, size, grid, prefix):
    vit = timm.create_model(name, pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    backbone = ViTBackbone(vit).eval()
    assert backbone.num_prefix_tokens == prefix
    x = torch.randn(2, 3, *size)
    cls, patches, g = backbone(x)
    assert g == grid and cls.shape == (2, 384) and patches.shape == (2, grid[0] * grid[1], 384)
    full = vit.forward_features(x)
    torch.testing.assert_close(patches, full[:, prefix:])
    torch.testing.assert_close(cls, full[:, 0])


def _fused_flags(backbone):
    return [b.attn.fused_attn for b in backbone.blocks]


def test_attention_kernel_follows_where_backward_runs():
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=4, dynamic_img_size=True)
    backbone = ViTBackbone(vit)
    x = torch.randn(2, 3, 32, 32)
    backbone(x)
    assert _fused_flags(backbone) == [False] * 4  # everything trains: matmul path for the backward
    with torch.no_grad():
        backbone(x)
    assert _fused_flags(backbone) == [True] * 4  # teacher / extraction: the fused kernel
    vit.requires_grad_(False)
    for block in list(vit.blocks)[2:]:
        block.requires_grad_(True)
    backbone(x)
    assert _fused_flags(backbone) == [True, True, False, False]  # frozen early blocks run no backward
    vit.requires_grad_(False)
    backbone(x)
    assert _fused_flags(backbone) == [True] * 4


def test_kernels_are_chosen_when_the_mode_changes_not_every_forward():
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    backbone = ViTBackbone(vit)
    x = torch.randn(2, 3, 32, 32)
    writes = []
    backbone.choose_attention = lambda device: writes.append(device.type)
    with torch.no_grad():
        backbone(x)
        backbone(x)
    assert writes == ["cpu"]
    backbone(x)  # a training forward: a CPU backward now runs
    backbone(x)
    assert writes == ["cpu", "cpu"]
    vit.blocks[0].requires_grad_(False)
    backbone(x)
    assert writes == ["cpu"] * 3


def test_both_attention_paths_give_the_same_outputs_and_gradients():
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    backbone = ViTBackbone(vit)
    x = torch.randn(2, 3, 32, 48)
    cls, patches, _ = backbone(x)
    (cls.square().sum() + patches.square().sum()).backward()
    matmul_grads = [p.grad.clone() for p in vit.parameters()]
    vit.zero_grad()
    for block in vit.blocks:
        block.attn.fused_attn = True
    full = vit.forward_features(x)
    (full[:, 0].square().sum() + full[:, 1:].square().sum()).backward()
    torch.testing.assert_close(full[:, 1:], patches)
    got, want = torch.cat([g.flatten() for g in matmul_grads]), torch.cat([p.grad.flatten() for p in vit.parameters()])
    # globally, not per tensor: the key bias's gradient is analytically zero (softmax ignores
    # a per-query constant), so its few float32 ulps of noise differ between the two paths
    assert (got - want).norm() <= 1e-5 * want.norm()


@pytest.mark.parametrize("name, size", [("vit_small_patch16_224", (32, 48)), ("vit_small_patch14_reg4_dinov2", (28, 42))])
def test_last_block_attention_queries_and_keys_from_the_blocks_weights(name, size):
    torch.manual_seed(0)
    vit = timm.create_model(name, pretrained=False, num_classes=0, depth=2, dynamic_img_size=True).eval()
    backbone = ViTBackbone(vit)
    x = torch.randn(2, 3, *size)
    with torch.no_grad():
        cls, patches, grid, attention, queries, keys = backbone.forward_with_last_attention(x)
        want_cls, want_patches, _ = backbone(x)
        tokens = vit.norm_pre(vit._pos_embed(vit.patch_embed(x)))
        tokens = vit.blocks[0](tokens)
        last = vit.blocks[-1]
        y = last.norm1(tokens)
        w, bias = last.attn.qkv.weight, last.attn.qkv.bias
    torch.testing.assert_close(cls, want_cls)
    torch.testing.assert_close(patches, want_patches)
    assert not last.attn.qkv._forward_hooks  # the normal forward is left as it was
    heads, c, p = last.attn.num_heads, vit.embed_dim, backbone.num_prefix_tokens
    d, n = c // heads, grid[0] * grid[1]
    assert attention.shape == (2, heads, n) and queries.shape == keys.shape == (2, n, c)
    for b in range(2):
        q_all = y[b] @ w[:c].T + bias[:c]
        k_all = y[b] @ w[c : 2 * c].T + bias[c : 2 * c]
        torch.testing.assert_close(queries[b], q_all[p:], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(keys[b], k_all[p:], rtol=1e-4, atol=1e-5)
        for h in range(heads):
            q_cls, k_h = q_all[0, h * d : (h + 1) * d], k_all[:, h * d : (h + 1) * d]
            logits = torch.stack([q_cls @ k_h[j] / d**0.5 for j in range(len(k_h))])
            row = torch.exp(logits - logits.max()) / torch.exp(logits - logits.max()).sum()
            torch.testing.assert_close(attention[b, h], row[p:], rtol=1e-4, atol=1e-6)


def test_patch_embedding_is_a_matmul_only_where_its_weights_train_on_cpu():
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=1, dynamic_img_size=True)
    keys = set(vit.state_dict())
    backbone = ViTBackbone(vit)
    proj = vit.patch_embed.proj
    assert isinstance(proj, PatchConv) and set(vit.state_dict()) == keys  # checkpoints load as before
    x = torch.randn(2, 3, 32, 48)
    backbone(x)
    assert proj.as_matmul
    with torch.no_grad():
        backbone(x)
    assert not proj.as_matmul  # extraction and export keep the convolution
    proj.requires_grad_(False)
    backbone(x)
    assert not proj.as_matmul


def test_patch_matmul_gives_the_convolutions_outputs_and_gradients():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(3, 384, 16, 16)
    matmul = copy.deepcopy(conv)
    matmul.__class__ = PatchConv
    matmul.as_matmul = True
    x = torch.randn(2, 3, 32, 48)
    want, got = conv(x), matmul(x)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    want.square().sum().backward()
    got.square().sum().backward()
    torch.testing.assert_close(matmul.weight.grad, conv.weight.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(matmul.bias.grad, conv.bias.grad, rtol=1e-4, atol=1e-4)
