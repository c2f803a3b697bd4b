"""The distillation-method registry: ``train.distill`` names a registered method, which owns its
crops, its teacher's targets, its loss and the rules of its settings; a new method is one class."""

import json
import math

import pytest
import torch
from torchvision.transforms.v2 import functional as TF

from adapt.augment.clips import ClipMultiCrop
from adapt.augment.dora_crops import DoRAClipCrops
from adapt.augment.multicrop import MultiCrop
from adapt.commands.build import distill_method
from adapt.commands.fit import fit
from adapt.config import Config, distill_settings, load_config
from adapt.errors import ConfigError
from adapt.losses import dino_loss
from adapt.training.distill import METHODS, DistillMethod, DistillTargets, MethodSettings, register
from tests.training.conftest import train_args


class MirrorCrops:
    """The frame at global_size for the teacher, mirrored for the student."""

    skip_same_view = False

    def __init__(self, size: int):
        self.size = size

    def __call__(self, frame):
        x = TF.to_dtype(TF.resize(TF.to_image(frame), [self.size, self.size], antialias=True), torch.float32, scale=True)
        return [x], [TF.horizontal_flip(x)]


@pytest.fixture
def mirror():
    """A toy method, registered for one test: all a new method is."""

    @register("mirror")
    class Mirror(DistillMethod):
        @classmethod
        def check(cls, s: MethodSettings) -> str | None:
            return f"crops.n_local={s.n_local}: train.distill=mirror takes no local crops" if s.n_local else None

        def make_crops(self, s: MethodSettings):
            return MirrorCrops(s.global_size)

        def targets(self, teacher, batch, device) -> DistillTargets:
            t_out = teacher([c.to(device) for c in batch["teacher"]])
            views = [c.to(device) for c in batch["student"]]
            return DistillTargets(t_out, lambda: views, torch.cat(t_out).float().mean(dim=0, keepdim=True))

        def loss(self, student_out, targets, center, teacher_temp):
            return dino_loss(student_out, targets.teacher, center, self.settings.student_temp, teacher_temp, n_global=1, skip_same_view=False)

    yield Mirror
    del METHODS["mirror"]


def test_a_method_registered_in_one_class_trains_a_run(mirror, train_route, tmp_path):
    cfg = load_config(None, train_args(train_route, tmp_path, "mirror", "train.regime=backbone", "head.name=gem", "train.distill=mirror", "crops.n_local=0"))
    method = distill_method(cfg)
    assert type(method) is mirror and isinstance(method.crops, MirrorCrops) and not method.clips
    rows = [json.loads(r) for r in (fit(cfg) / "train_log.jsonl").read_text().splitlines()]
    assert len(rows) == 6 and all(math.isfinite(r["loss_dist"]) and r["loss_dist"] > 0 for r in rows)
    # its own rule is asked at load, where the regime distils
    with pytest.raises(ConfigError, match=r"^crops.n_local=2: train.distill=mirror takes no local crops$"):
        load_config(None, ["train.regime=joint", "train.distill=mirror", "crops.n_local=2"])
    load_config(None, ["train.regime=head", "train.distill=mirror", "crops.n_local=2"])


def test_an_unknown_method_fails_at_load_listing_the_valid_ones():
    with pytest.raises(ConfigError) as e:
        load_config(None, ["train.distill=dinoo"])
    # the valid names are the registry's: adding a method is its own file and its tests
    assert f"train.distill: unknown name 'dinoo' (did you mean 'dino'?); valid: {', '.join(sorted(METHODS))}" in str(e.value)


def test_registering_a_name_twice_or_no_method_fails():
    with pytest.raises(ValueError, match="registered twice"):
        register("dino")(type("Other", (DistillMethod,), {}))
    with pytest.raises(TypeError, match="no DistillMethod"):
        register("plain")(type("Plain", (), {}))
    assert {"dino", "dora", "temporal_dino"} <= set(METHODS) and all(METHODS[n].name == n for n in METHODS)


def test_the_settings_defaults_are_the_configs():
    assert distill_settings(Config()) == MethodSettings()


@pytest.mark.parametrize(
    "name, crops, clips, skip",
    [("dino", MultiCrop, False, True), ("temporal_dino", ClipMultiCrop, True, False), ("dora", DoRAClipCrops, True, False)],
)
def test_each_method_owns_its_crops(name, crops, clips, skip):
    method = distill_method(load_config(None, [f"train.distill={name}", "crops.n_local=3", "video.dora_precrop_scale=[0.5,1.0]"]))
    assert type(method) is METHODS[name] and method.clips is clips
    assert isinstance(method.crops, crops) and method.crops.skip_same_view is skip
    assert getattr(method.crops, "multicrop", method.crops).n_local == 3  # ClipMultiCrop wraps a MultiCrop
    if name == "dora":
        assert method.crops.precrop_scale == (0.5, 1.0)
