import pytest
import timm
import torch

from adapt.models.backbone import ViTBackbone


@pytest.mark.parametrize("name, size, grid, prefix", [
    ("vit_small_patch16_224", (32, 48), (2, 3), 1),
    ("vit_small_patch14_dinov2", (28, 42), (2, 3), 1),
    ("vit_small_patch14_reg4_dinov2", (56, 28), (4, 2), 5),
])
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
