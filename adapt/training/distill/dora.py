"""DoRA (Venkataramanan et al., ICLR 2024): objects found in the teacher's last-layer attention on
a clip's first frame are tracked through its frames; the student sees each frame's global crop
masked to each object, plus local crops of that frame, with one global crop box per clip."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from adapt.augment.dora_crops import DoRAClipCrops
from adapt.errors import ConfigError
from adapt.losses import dora_loss, mask_images, track_objects
from adapt.training.distill.registry import DistillMethod, DistillTargets, MethodSettings, register


@register("dora")
class DoRA(DistillMethod):
    clips = True

    def make_crops(self, s: MethodSettings):
        return DoRAClipCrops(s.n_global, s.n_local, s.global_size, s.local_size, s.global_scale, s.local_scale, s.dora_precrop_scale)

    def targets(self, teacher, batch: dict, device) -> DistillTargets:
        """``batch["teacher"]``: G global crops (B, T, 3, S, S) of B clips of T frames;
        ``batch["student"]``: L local crops (B, T, 3, s, s). The teacher tracks objects through
        each (global crop, clip) pair; the student sees every object's masked copy of every
        global crop and the local crops, each paired with the teacher's view of the same frame."""
        s = self.settings
        crops = torch.stack([c.to(device, non_blocking=True) for c in batch["teacher"]])
        g, b, t = crops.shape[:3]
        clips = crops.flatten(0, 1)
        t_out, patches, attention, queries, keys = teacher.track(clips.flatten(0, 1))
        n_heads = attention.shape[1]
        if not 1 <= s.dora_objects <= n_heads:
            raise ConfigError(f"video.dora_objects: {s.dora_objects} objects need as many attention heads, the ViT has {n_heads}")

        def per_clip(x):
            return x.unflatten(0, (g * b, t))

        def views() -> list[torch.Tensor]:
            # one draw per step from the generator that checkpoints save: a resumed run tracks the same heads
            heads = torch.randperm(n_heads)[: s.dora_objects].to(device)
            with torch.no_grad():
                masks = track_objects(
                    per_clip(attention)[:, 0],
                    per_clip(queries)[:, 0],
                    per_clip(patches)[:, 0],
                    per_clip(keys),
                    heads,
                    s.dora_sinkhorn_iters,
                    s.dora_sinkhorn_eps,
                )
                masked = mask_images(clips.unsqueeze(2), masks, teacher.backbone.grid(*crops.shape[-2:]))
            # (G*B, T, k, ...) -> k*G views of (B*T) frames, rows ordered as the teacher's (clip, frame)
            masked_views = list(masked.unflatten(0, (g, b)).permute(3, 0, 1, 2, 4, 5, 6).flatten(2, 3).flatten(0, 1))
            return masked_views + [c.to(device, non_blocking=True).flatten(0, 1) for c in batch["student"]]

        return DistillTargets(list(t_out.chunk(g)), views, t_out.float().mean(dim=0, keepdim=True))

    def loss(self, student_out: Sequence[torch.Tensor], targets: DistillTargets, center: torch.Tensor, teacher_temp: float) -> torch.Tensor:
        # the views start with the masked copies, one per object of each global crop
        m = self.settings.dora_objects * len(targets.teacher)
        return dora_loss(student_out[:m], student_out[m:], targets.teacher, center, student_temp=self.settings.student_temp, teacher_temp=teacher_temp)
