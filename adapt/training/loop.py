"""The stage loop: schedules, optimiser steps, EMA teacher, centring, logging, checkpoints,
and an optional monitor of the networks every N steps (``adapt pretrain`` evaluates its EMA
teacher with it)."""

from __future__ import annotations

import contextlib
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from adapt.augment.lowlight import LowLight
from adapt.errors import AdaptError
from adapt.losses import combine_losses, update_center
from adapt.training import distributed
from adapt.training.batches import StepBatches
from adapt.training.checkpoint import CheckpointKeeper, rng_state, set_rng_state, truncate_log
from adapt.training.ema import ema_update
from adapt.training.feature_cache import FeatureCache
from adapt.training.grads import cancel_last_layer_grads, clip_gradients
from adapt.training.run import Stage, TrainingRun
from adapt.training.schedules import cosine_schedule, teacher_temp_schedule
from adapt.training.step import retrieval_loss, student_inputs
from adapt.training.student import make_optimizer, set_trainable
from adapt.utils.console import StepProgress, notice
from adapt.utils.device import autocast

# the weights' L2 norm may grow to this many times its value at the run's start; beyond,
# the run has diverged (its next loss would be huge or NaN)
WEIGHT_GROWTH = 20.0


class TrainingDiverged(AdaptError):
    """A non-finite loss or exploding weights: the run stops and keeps its last good checkpoint."""


class StageRunner:
    """Runs the stages of a ``TrainingRun``, logging to ``run_dir`` and checkpointing to
    ``ckpt_path``. The run's ``monitor() -> {name: value}``, when it has one, is called before
    the first step, every ``monitor_every`` steps (0: never in between) and after the last, on
    the main rank, and its rows go to ``monitor.jsonl`` beside ``train_log.jsonl``."""

    def __init__(self, run: TrainingRun, run_dir: Path, ckpt_path: Path):
        self.s = run.settings
        self.stages = run.stages
        self.student, self.teacher, self.data, self.planner = run.student, run.teacher, run.data, run.planner
        # what a step calls: the student, or during a stage under torchrun its DDP wrapper
        self.model = run.student
        self.device, self.precision, self.world = run.device, run.precision, run.world
        self.run_dir, self.ckpt_path = run_dir, ckpt_path
        self.checkpoints = CheckpointKeeper(ckpt_path, self.world.main)
        self.weight_norm0 = None  # the weights' norm at the run's start (kept by checkpoints)
        self.lr = 0.0  # of the last step, for the divergence message
        self.log_path = run_dir / "train_log.jsonl"
        self.monitor_path = run_dir / "monitor.jsonl"
        self.monitor, self.monitor_every = run.monitor, run.monitor_every
        self.monitored_step = -1
        # seconds spent in this run's steps (monitoring and checkpoints included), summed over
        # every session that resumed it; steps redone after a kill count again
        self.elapsed = 0.0
        self._tick = time.perf_counter()
        self.scaler = torch.amp.GradScaler("cuda") if self.precision == "fp16" else None
        self.center = None
        self.global_step = 0
        self.last_losses: dict[str, float] = {}  # of the last step, for the end-of-training line
        self.method, self.params = self.s.method, self.s.losses

    # ------------------------------------------------------------------ stages

    def run(self, state: dict | None) -> None:
        """Train every stage, from ``state`` (a resume checkpoint) when given."""
        self.init_center()
        self._tick = time.perf_counter()
        start = (0, 0, 0)
        self.checkpoints.clear_waiting()
        if state is not None:
            self._restore(state)
            start = (state["stage"], state["epoch"], state["step"])
        elif self.world.main:
            self.log_path.unlink(missing_ok=True)
            self.monitor_path.unlink(missing_ok=True)
        self.weight_norm0 = (state or {}).get("weight_norm0") or self._weight_norm()
        try:
            self._run_stages(state, start)
        finally:
            # its weights were checked; only a diverging loss (which discarded it) disowns it
            self.checkpoints.confirm()
        notice(self.summary())

    def summary(self) -> str:
        """One line at the end: steps, final losses and the time spent training (summed over
        every session of a resumed run)."""
        names = " + ".join(s.name for s in self.stages)
        head = f"trained {names}: {self.global_step} steps in {self._clock():.1f} s"
        if "loss" not in self.last_losses:
            return f"{head}; no step ran in this session"
        terms = ", ".join(f"{k} {v:.4g}" for k, v in self.last_losses.items() if k != "loss")
        return f"{head}; final loss {self.last_losses['loss']:.4g} ({terms})"

    def _run_stages(self, state: dict | None, start: tuple[int, int, int]) -> None:
        stages = self.stages
        if self.monitored_step < 0:
            self._monitor("start", 0)
        for i, stage in enumerate(stages):
            if i < start[0]:
                continue
            resume = start if i == start[0] else (i, 0, 0)
            if i > 0 and resume[1:] == (0, 0) and stages[i - 1].distill and not stage.train_backbone:
                # "1st DoRA, 2nd aggregation": the head learns on the adapted backbone that DINO
                # and DoRA release and that the backbone-only rows evaluate, the EMA teacher's
                self.student.backbone.load_state_dict(self.teacher.backbone.state_dict())
            self._run_stage(i, stage, resume[1], resume[2], state if i == start[0] else None)
        if self.monitored_step != self.global_step:
            self._monitor("end", stages[-1].epochs if stages else 0)

    def init_center(self) -> None:
        """The DINO centre a fresh run starts from: the one its DINO head's checkpoint was
        trained with, zeros for a new head (a resumed run's own replaces it, ``_restore``)."""
        if self.teacher is not None:
            self.center = self.student.dino_head.start_center.detach().clone().float().to(self.device)

    def _schedules(self, stage: Stage, steps: int) -> dict[str, np.ndarray]:
        o, d = self.s.optim, self.s.distill
        # one scaling rule for every stage (lr_batch), whatever its batches are
        lr = o.lr * o.lr_batch * self.world.size / 256
        return {
            "lr": cosine_schedule(lr, o.min_lr, stage.epochs, steps, stage.warmup_epochs),
            "wd": cosine_schedule(o.weight_decay, o.weight_decay_end, stage.epochs, steps),
            "momentum": cosine_schedule(d.ema_momentum, d.ema_momentum_end, stage.epochs, steps),
            "teacher_temp": teacher_temp_schedule(d.warmup_teacher_temp, d.teacher_temp, d.warmup_teacher_temp_epochs, stage.epochs, steps),
        }

    def _feature_cache(self, stage: Stage) -> FeatureCache | None:
        s = self.s
        if not stage.retrieval or stage.train_backbone or s.feature_cache == "none" or s.lowlight is not None:
            return None
        disk = s.feature_cache == "disk"
        return FeatureCache.build(
            self.student.backbone,
            self.data.frames,
            s.image_size,
            crop_ratio=s.crop_ratio,
            device=self.device,
            precision=self.precision,
            batch_size=s.cache_batch_size,
            disk_dir=s.feature_cache_dir if disk else None,
            fingerprint=self.student.vpr().fingerprint() if disk else "",
        )

    def _run_stage(self, index: int, stage: Stage, epoch0: int, step0: int, state: dict | None) -> None:
        s = self.s
        set_trainable(
            self.student,
            backbone=stage.train_backbone,
            head=stage.retrieval,
            dino_head=stage.distill,
            last_blocks=s.trainable_blocks,
        )
        optimizer = make_optimizer(self.student)
        if state is not None and state["optimizer"] is not None:
            optimizer.load_state_dict(state["optimizer"])
        steps = self.planner.steps(stage.retrieval, stage.distill)
        sched = self._schedules(stage, steps)
        # building the cache draws from the torch RNG (its DataLoader's seed): a run resumed
        # inside the stage restored the RNG of a moment after that draw, so it must not draw again
        with torch.random.fork_rng(devices=[]) if (epoch0, step0) != (0, 0) else contextlib.nullcontext():
            cache = self._feature_cache(stage)
        lowlight = s.lowlight
        # after set_trainable: DDP hooks the parameters that require grad when it is built
        self.model = distributed.data_parallel(self.student, self.world, self.device)
        if self.model is not self.student:
            notice(f"stage {stage.name}: DistributedDataParallel over {self.world.size} ranks ({distributed.backend()})")
        bar = StepProgress(stage.epochs * steps, epoch0 * steps + step0, desc=f"stage {stage.name}")
        for epoch in range(epoch0, stage.epochs):
            plan = self.planner.plan(index, epoch, stage.retrieval, stage.distill)
            batches = self.batches(stage, plan, cache, lowlight, step0 if epoch == epoch0 else 0)
            loader = torch.utils.data.DataLoader(batches, batch_size=None, shuffle=False, num_workers=s.num_workers, generator=torch.Generator().manual_seed(0))
            self.student.train()
            if not stage.train_backbone:
                # a frozen backbone computes features, as at evaluation: no drop path
                self.student.backbone.eval()
            for batch in loader:
                if "error" in batch:  # a bad frame met in a worker (see StepBatches)
                    raise batch["error"]
                step = batch["step"]
                it = epoch * steps + step
                logged = self._step(stage, batch, optimizer, sched, it, epoch, cache)
                self.global_step += 1
                self.last_losses = {k: v for k, v in logged.items() if k.startswith("loss")}
                bar.update({k: f"{v:.3f}" for k, v in self.last_losses.items()})
                self._log({"stage": stage.name, "epoch": epoch, "step": step, "global_step": self.global_step, **logged})
                if self.monitor_every and self.global_step % self.monitor_every == 0:
                    # before the checkpoint of the same step: a run resumed from that
                    # checkpoint must not owe this row
                    self._monitor(stage.name, epoch)
                if s.checkpoint_every and (step + 1) % s.checkpoint_every == 0 and step + 1 < steps:
                    self._checkpoint(index, epoch, step + 1, optimizer)
            last = epoch + 1 == stage.epochs
            self._checkpoint(index + 1 if last else index, 0 if last else epoch + 1, 0, None if last else optimizer)
        bar.close()
        # the wrapper and its gradient hooks go before the next stage trains other parts
        self.model = self.student

    def batches(self, stage: Stage, plan, cache: FeatureCache | None, lowlight: LowLight | None, start: int = 0) -> StepBatches:
        """The tensors of ``plan``'s steps from ``start`` on, as this stage feeds them."""
        return StepBatches(
            plan,
            self.data.frames,
            self.s.image_size,
            self.s.crop_ratio,
            multicrop=self.method.crops if stage.distill else None,
            lowlight=lowlight,
            load_retrieval_images=cache is None,
            crop_source_side=self.s.crop_source_side,
            start=start,
        )

    # ------------------------------------------------------------------ one step

    def losses(self, stage: Stage, batch: dict, teacher_temp: float, cache: FeatureCache | None):
        """(loss terms, their weights, the teacher's mean output or None) of one batch: the
        teacher's targets, one call of the student for both branches, then their losses."""
        terms, weights = {}, {}
        with autocast(self.device, self.precision):
            targets = self.method.targets(self.teacher, batch, self.device) if stage.distill else None
            out = self.model(student_inputs(batch, stage.retrieval, cache, targets, self.device))
            if stage.retrieval:
                terms["loss_ret"] = retrieval_loss(out.descriptors, batch, self.params)
                weights["loss_ret"] = self.s.l_ret if stage.distill else 1.0
            if stage.distill:
                terms["loss_dist"] = self.method.loss(out.distill, targets, self.center, teacher_temp)
                weights["loss_dist"] = self.s.l_dist if stage.retrieval else 1.0
        return terms, weights, targets.mean if targets is not None else None

    def _step(self, stage, batch, optimizer, sched, it, epoch, cache) -> dict:
        o, d = self.s.optim, self.s.distill
        for group in optimizer.param_groups:
            group["lr"] = float(sched["lr"][it])
            if group["apply_wd"]:
                group["weight_decay"] = float(sched["wd"][it])
        terms, weights, teacher_mean = self.losses(stage, batch, float(sched["teacher_temp"][it]), cache)
        total, logged = combine_losses(terms, weights)
        self.lr = float(sched["lr"][it])
        if not all(math.isfinite(v) for v in logged.values()):
            values = ", ".join(f"{k}={v}" for k, v in logged.items())
            self.checkpoints.discard()
            raise TrainingDiverged(f"non-finite loss in stage {stage.name}, epoch {epoch}, step {batch['step']} ({values}); {self._advice()}")
        self.checkpoints.confirm()
        optimizer.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(total).backward()
            self.scaler.unscale_(optimizer)
        else:
            total.backward()
        if o.clip_grad:
            clip_gradients(self.student, o.clip_grad)
        if stage.distill:
            cancel_last_layer_grads(self.student.dino_head, epoch, d.freeze_last_layer_epochs)
        if self.scaler is not None:
            self.scaler.step(optimizer)
            self.scaler.update()
        else:
            optimizer.step()
        if stage.distill:
            ema_update(self.teacher, self.student, float(sched["momentum"][it]))
            self.center = update_center(self.center, distributed.mean(teacher_mean, self.world), d.center_momentum)
        logged["loss"] = logged.pop("total")
        logged["lr"] = float(sched["lr"][it])
        return logged

    # ------------------------------------------------------------------ state

    def _clock(self) -> float:
        now = time.perf_counter()
        self.elapsed += now - self._tick
        self._tick = now
        return self.elapsed

    def _log(self, row: dict, path: Path | None = None) -> None:
        elapsed = self._clock()
        if self.world.main:
            with open(path or self.log_path, "a") as f:
                f.write(json.dumps({**row, "elapsed_s": round(elapsed, 3), "time": time.time()}) + "\n")

    def _monitor(self, stage: str, epoch: int) -> None:
        """One monitor row at the current step. The monitor runs on saved and restored RNG
        states, so monitoring (its data loaders draw seeds) never changes what trains."""
        if self.monitor is None:
            return
        if self.world.main:
            saved = rng_state()
            t0 = time.perf_counter()
            try:
                values = self.monitor()
            finally:
                set_rng_state(saved)
            row = {"stage": stage, "epoch": epoch, "global_step": self.global_step, **values, "monitor_s": round(time.perf_counter() - t0, 3)}
            self._log(row, self.monitor_path)
        self.monitored_step = self.global_step

    def _weight_norm(self) -> float:
        return float(torch.linalg.vector_norm(torch.stack([p.detach().float().norm() for p in self.student.parameters()])))

    def _advice(self) -> str:
        """What was in force, where the last good checkpoint is, and what to change."""
        o = self.s.optim
        tries = ["a lower optim.lr", f"optim.clip_grad below {o.clip_grad:g}" if o.clip_grad else "optim.clip_grad=1.0"]
        if self.precision != "fp32":
            tries.append("runtime.precision=fp32")
        last = self.ckpt_path if self.ckpt_path.exists() else "none yet"
        return (
            f"lr {self.lr:.3g} (optim.lr={o.lr:g} at optim.lr_batch={o.lr_batch}), "
            f"optim.clip_grad={o.clip_grad:g}{' (off)' if not o.clip_grad else ''}, precision {self.precision}; "
            f"last good checkpoint: {last} (resuming this config diverges here again); "
            f"try {', '.join(tries)} under another name="
        )

    def _checkpoint(self, stage: int, epoch: int, step: int, optimizer) -> None:
        """Position (stage, epoch, step) is the next step to run. Weights beyond
        ``WEIGHT_GROWTH`` times the start's norm (or not finite) stop the run instead."""
        norm = self._weight_norm()  # every rank: they hold the same weights and stop together
        if not math.isfinite(norm) or norm > WEIGHT_GROWTH * self.weight_norm0:
            self.checkpoints.discard()
            raise TrainingDiverged(
                f"weights diverged by global step {self.global_step} (stage {stage}, epoch {epoch}, step {step} would run next): "
                f"their norm is {norm:.4g}, over {WEIGHT_GROWTH:g}x the run's start ({self.weight_norm0:.4g}); {self._advice()}"
            )
        if not self.world.main:
            return
        self.checkpoints.save(
            {
                "config": self.s.config_yaml,
                "stage": stage,
                "epoch": epoch,
                "step": step,
                "global_step": self.global_step,
                "elapsed_s": self._clock(),
                "student": self.student.state_dict(),
                "teacher": self.teacher.state_dict() if self.teacher is not None else {},
                "center": self.center,
                "optimizer": optimizer.state_dict() if optimizer is not None else None,
                "scaler": self.scaler.state_dict() if self.scaler is not None else None,
                "rng": rng_state(),
                "weight_norm0": self.weight_norm0,
            },
        )

    def _restore(self, state: dict) -> None:
        self.student.load_state_dict(state["student"])
        if self.teacher is not None:
            self.teacher.load_state_dict(state["teacher"])
            self.center = state["center"].to(self.device)
        if self.scaler is not None and state["scaler"]:
            self.scaler.load_state_dict(state["scaler"])
        self.global_step = state["global_step"]
        self.elapsed = state["elapsed_s"]
        set_rng_state(state["rng"])
        if self.world.main:
            truncate_log(self.log_path, self.global_step)
            monitored = truncate_log(self.monitor_path, self.global_step)
            self.monitored_step = monitored[-1]["global_step"] if monitored else -1
