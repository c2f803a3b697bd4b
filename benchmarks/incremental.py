"""A route that grows: incremental adaptation against a full re-adaptation, drive by drive.

    python benchmarks/incremental.py [--choose] [--seeds 1] [--frames 150] [--quick] [--keep DIR]

On the procedural world of seed 0 (the demo's target world), rendered by `adapt synth`, the
stream day -> day_offset -> night -> late_afternoon: each drive is one traversal's frames
folder, `adapt route ingest`-ed into the route, then `adapt route adapt --promote` in two route
folders: incremental (the default: from the active version's state, on the new drive plus a
replay sample of the earlier ones, for continue_fraction of the epochs) and full
(`--from-start`, every drive so far from the start weights). --promote in both, so the gate
does not decide the comparison; what it decided for the incremental versions is reported.
The first step (day alone) is one adaptation that both arms share.

Reported per step: R@1 per condition (each later drive against day, single frames, on the
test blocks) with its 95 % interval over the queries, the optimiser steps (version.json),
ΔR@1 incremental - full with its paired interval, and each earlier condition's change from
the previous step (forgetting); then the issue's targets, met / not met / inconclusive.

--choose first picks train.replay_fraction and train.continue_fraction on the validation
world (seed 501, the study's: never the reported one), at its first increment (day, then
day_offset), and runs the reported stream with what it chose. Without it the stream runs with
the schema's values, and the report keeps the last choice that incremental.json holds.
--quick: a smoke run of a minute or two (tiny route, 64 px, 2 epochs, 2 candidates), written
to the work folder instead of reports/bench.

The schedule is configs/cpu_small.yaml (4 epochs, 112 px, ViT-S/16 from the generic checkpoint)
with train.steps_per_epoch=0 by default: one pass of the train blocks per epoch, as a route's
default schedule, so that a re-adaptation on more drives costs more steps (cpu_small's 16-step
cap would make the step share the epochs' alone), and data.splits=[0.4, 0.1, 0.5]: a short
train block keeps the 2-core budget, a long test block gives the intervals their queries.
cpu_small.yaml sets train.epochs, which `route adapt` counts as the user's own (it then continues for all of
them), so the incremental arm passes the continuation's epochs, max(1, ceil(epochs *
continue_fraction)), as `route adapt` computes them from a schedule it did not count as set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from _common import BENCH, ROOT, machine, write
from _incremental_report import RULE, analyse, chance_of, choose, first_hits, numbers, render, serialisable_choice, stored_choice

from adapt.config import load_config
from adapt.utils.io import atomic_write_json

WORLD_SEED = 0  # the demo's target world: reported
VAL_SEED = 501  # the study's validation world: choices only
STREAM = ("day", "day_offset", "night", "late_afternoon")
TITLE = "A route that grows: incremental adaptation against a full re-adaptation"
CONFIG = ROOT / "configs" / "cpu_small.yaml"
WEIGHTS = ROOT / "experiments" / "pretrain" / "generic_vits16.safetensors"
# a short train block keeps the 2-core budget; a long test block gives the intervals queries
SPLITS = (0.4, 0.1, 0.5)
REPLAY = (0.1, 0.25, 0.5)
CONTINUE = (0.25, 0.34, 0.5)


@dataclasses.dataclass(frozen=True)
class Plan:
    frames: int
    render_size: int
    steps_per_epoch: int | None  # None: cpu_small.yaml's own (16)
    seeds: tuple[int, ...]
    extra: tuple[str, ...]  # overrides of the schedule (quick: smaller and shorter)
    replay: tuple[float, ...] = REPLAY
    cont: tuple[float, ...] = CONTINUE

    def overrides(self, seed: int) -> list[str]:
        return [
            "model.backbone=vit_small_patch16_224",
            f"model.weights={WEIGHTS}",
            "runtime.device=cpu",
            f"data.splits=[{','.join(f'{x:g}' for x in SPLITS)}]",
            *([f"train.steps_per_epoch={self.steps_per_epoch}"] if self.steps_per_epoch is not None else []),
            f"seed={seed}",
            *self.extra,
        ]


def schedule(plan: Plan):
    return load_config(CONFIG, plan.overrides(0))


def continue_epochs(epochs: int, fraction: float) -> int:
    """What `route adapt` continues for when train.epochs is not the user's (adapt.routes.adaptation)."""
    return max(1, math.ceil(epochs * fraction))


class Runner:
    """The `adapt` commands, each in its own process (as a robot owner runs them), logged."""

    def __init__(self, work: Path):
        self.work = work
        self.log = work / "commands.log"
        self.env = {**os.environ, "ADAPT_CACHE": str(work / "cache"), "PYTHONUNBUFFERED": "1"}

    def __call__(self, *args: str) -> float:
        cmd = [sys.executable, "-m", "adapt", *args]
        t0 = time.perf_counter()
        done = subprocess.run(cmd, cwd=ROOT, env=self.env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        with self.log.open("a") as f:
            f.write(f"$ adapt {shlex.join(args)}  # {wall:.1f} s, rc {done.returncode}\n{done.stdout}{done.stderr}\n")
        if done.returncode:
            tail = "\n".join((done.stdout + done.stderr).splitlines()[-25:])
            raise SystemExit(f"`adapt {shlex.join(args)}` failed (rc {done.returncode}):\n{tail}\n(full log: {self.log})")
        return wall


class Route:
    def __init__(self, run: Runner, root: Path, name: str = "r"):
        self.run, self.root, self.name = run, root, name

    @property
    def dir(self) -> Path:
        return self.root / self.name

    def ingest(self, world: Path, condition: str) -> None:
        self.run("route", "ingest", str(world / condition / "frames"), "--route", self.name, "--name", condition, "--root", str(self.root))

    def adapt(self, overrides: list[str], from_start: bool) -> dict:
        flags = ["--promote", *(["--from-start"] if from_start else [])]
        before = set(self._versions())
        wall = self.run("route", "adapt", "--root", str(self.root), *flags, self.name, str(CONFIG), *overrides)
        new = [v for v in self._versions() if v not in before and v != "v000"]
        if len(new) != 1:
            raise SystemExit(f"route {self.dir}: expected one new version, found {new}")
        folder = self.dir / "models" / new[0]
        info = json.loads((folder / "version.json").read_text())
        cfg = yaml.safe_load((folder / "config.yaml").read_text())
        hits = first_hits(folder / "per_query.jsonl")
        chance = chance_of(folder / "metrics.json")
        # the gate measured the same model on the same queries: both must agree
        for c, r1 in (info.get("metrics") or {}).items():
            if c in hits and abs(sum(hits[c]) / len(hits[c]) - r1) > 1e-9:
                raise SystemExit(f"{folder}: per_query.jsonl R@1 of {c} differs from the gate's ({r1})")
        return {
            "version": new[0],
            "parent": info["parent"],
            "steps": int(info["steps"]),
            "steps_total": int(info["steps_total"]),
            "epochs": int(cfg["train"]["epochs"]),
            "replay": list(cfg["train"].get("replay") or []),
            "gate": info.get("gate"),
            "hits": hits,
            "chance": chance,
            "wall_s": wall,
        }

    def _versions(self) -> list[str]:
        folder = self.dir / "models"
        return sorted(p.name for p in folder.iterdir() if (p / "version.json").is_file()) if folder.is_dir() else []

    def copy(self, root: Path) -> Route:
        shutil.copytree(self.dir, root / self.name)
        return Route(self.run, root, self.name)


def render_world(run: Runner, out: Path, seed: int, plan: Plan, traversals) -> Path:
    run("synth", "--out", str(out), "--seed", str(seed), "--frames", str(plan.frames), "--traversals", ",".join(traversals), "--size", str(plan.render_size))
    return out


def incremental_overrides(plan: Plan, seed: int, replay: float, cont: float, schema) -> list[str]:
    """The incremental arm's overrides: the continuation's epochs (see the module docstring),
    and the two fractions where they are not the schema's."""
    out = plan.overrides(seed) + [f"train.epochs={continue_epochs(schedule(plan).train.epochs, cont)}"]
    if replay != schema.replay_fraction:
        out.append(f"train.replay_fraction={replay:g}")
    if cont != schema.continue_fraction:
        out.append(f"train.continue_fraction={cont:g}")
    return out


def stream(run: Runner, work: Path, world: Path, plan: Plan, replay: float, cont: float) -> list[dict]:
    """Every step of the stream, per arm, per seed; then merged over seeds."""
    schema = load_config().train
    per_seed = []
    for seed in plan.seeds:
        inc = Route(run, work / f"incremental_s{seed}")
        inc.ingest(world, STREAM[0])
        print(f"[seed {seed}] step 1: {STREAM[0]} (both arms)", flush=True)
        first = inc.adapt(plan.overrides(seed), from_start=True)
        full = inc.copy(work / f"full_s{seed}")
        steps = [{"drives": [STREAM[0]], "new": STREAM[0], "shared": True, "arms": {"incremental": first, "full": first}}]
        for k, cond in enumerate(STREAM[1:], 2):
            for r in (inc, full):
                r.ingest(world, cond)
            print(f"[seed {seed}] step {k}: + {cond}: incremental", flush=True)
            a = inc.adapt(incremental_overrides(plan, seed, replay, cont, schema), from_start=False)
            if a["parent"] == "v000" or not a["replay"]:
                raise SystemExit(f"step {k}: the incremental arm did not continue (parent {a['parent']}, replay {a['replay']})")
            print(f"[seed {seed}] step {k}: + {cond}: full", flush=True)
            b = full.adapt(plan.overrides(seed), from_start=True)
            steps.append({"drives": list(STREAM[:k]), "new": cond, "arms": {"incremental": a, "full": b}})
        per_seed.append(steps)
    merged = []
    for k, step in enumerate(per_seed[0]):
        arms = {}
        for arm in ("incremental", "full"):
            runs = [s[k]["arms"][arm] for s in per_seed]
            arms[arm] = {
                "versions": [r["version"] for r in runs],
                "steps": runs[0]["steps"],
                "steps_total": runs[0]["steps_total"],
                "steps_per_seed": [r["steps"] for r in runs],
                "epochs": runs[0]["epochs"],
                "gates": [r["gate"] for r in runs],
                "wall_s": [r["wall_s"] for r in runs],
                "hits": {c: [r["hits"][c] for r in runs] for c in runs[0]["hits"]},
                "chance": runs[0]["chance"],  # the test blocks' ground truth: one for every seed
            }
        merged.append({**{k2: v for k2, v in step.items() if k2 != "arms"}, "arms": arms})
    return merged


def replay_sizes(route: Route, plan: Plan) -> dict[float, int]:
    """Frames of day's train block that each replay fraction replays (a short block is replayed
    in runs of at least max(8, 4 * pos_window, clip frames), so small fractions can coincide)."""
    from adapt.commands.build.data import build_route, replay_sample, split_route

    cfg = load_config(CONFIG, plan.overrides(0) + ["data.format=route", f"data.root={route.dir}", "data.database=day", "data.queries=[day_offset]"])
    n = len(split_route(build_route(cfg.data), cfg.data)["day"]["train"])
    run = max(8, 4 * cfg.infonce.pos_window, cfg.video.clip_len * cfg.video.clip_stride)
    return {r: len(replay_sample(n, r, run)) for r in plan.replay}


def choose_defaults(run: Runner, work: Path, plan: Plan, command: str) -> dict:
    """The first increment of the validation world under each candidate (runs that differ only
    in a continue fraction of the same epochs are one run)."""
    schema = load_config().train
    world = render_world(run, work / "val_world", VAL_SEED, plan, STREAM[:2])
    seed = plan.seeds[0]
    base = Route(run, work / "val_base")
    base.ingest(world, STREAM[0])
    print("[choose] day from the start", flush=True)
    base.adapt(plan.overrides(seed), from_start=True)
    base.ingest(world, STREAM[1])
    print("[choose] + day_offset: full", flush=True)
    full = base.copy(work / "val_full").adapt(plan.overrides(seed), from_start=True)
    epochs = schedule(plan).train.epochs
    replayed = replay_sizes(base, plan)
    runs, candidates = {}, []
    for r in plan.replay:
        for c in plan.cont:
            e = continue_epochs(epochs, c)
            same = runs.get((replayed[r], e))
            if same is None:
                print(f"[choose] + day_offset: replay {r:g}, continue {c:g} ({e} epochs, {replayed[r]} day frames replayed)", flush=True)
                try:
                    out = base.copy(work / f"val_r{r:g}_c{c:g}").adapt(incremental_overrides(plan, seed, r, c, schema), from_start=False)
                except SystemExit as failed:  # a candidate that cannot run is a finding, not the end of the choice
                    said = [line for line in str(failed).splitlines() if line.startswith("adapt: error:")]
                    out = {"error": (said or str(failed).splitlines())[-1].removeprefix("adapt: error: ")}
                runs[(replayed[r], e)] = (r, c, out)
                same_as = None
            else:
                same_as, out = f"replay {same[0]:g}, continue {same[1]:g}", same[2]
            candidates.append(
                {
                    "replay_fraction": r,
                    "continue_fraction": c,
                    "epochs": e,
                    "error": out.get("error"),
                    "steps": out.get("steps", 0),
                    "full_steps": full["steps"],
                    "hits": out["hits"][STREAM[1]] if "hits" in out else [],
                    "same_run_as": same_as,
                    "replayed_frames": replayed[r],
                }
            )
    default = {"replay_fraction": schema.replay_fraction, "continue_fraction": schema.continue_fraction, "full_hits": full["hits"][STREAM[1]]}
    if not any((c["replay_fraction"], c["continue_fraction"]) == (default["replay_fraction"], default["continue_fraction"]) for c in candidates):
        raise SystemExit("the schema's replay_fraction / continue_fraction are not among the candidates")
    picked = choose(candidates, default)
    chosen = picked["chosen"]
    return serialisable_choice(
        {
            **picked,
            "command": command,
            "date": machine()["date"],
            "world_seed": VAL_SEED,
            "frames": plan.frames,
            "epochs": epochs,
            "full_steps": full["steps"],
            "full_r1": sum(full["hits"][STREAM[1]]) / len(full["hits"][STREAM[1]]),
            "schema": {"replay_fraction": schema.replay_fraction, "continue_fraction": schema.continue_fraction},
            "differs": (chosen["replay_fraction"], chosen["continue_fraction"]) != (schema.replay_fraction, schema.continue_fraction),
            "rule": RULE,
        }
    )


def add_chance(result: dict, work: Path) -> None:
    """R@1 at chance into a result recorded before it was, from the versions' metrics.json in
    the run's kept work folder (``--keep``); the first seed's, as every seed has the same."""
    seed = result["seeds"][0]
    for step in result["steps"]:
        for arm, a in step["arms"].items():
            if "chance" not in a:
                root = work / f"{'full' if arm == 'full' and not step.get('shared') else 'incremental'}_s{seed}"
                a["chance"] = chance_of(root / "r" / "models" / a["versions"][0] / "metrics.json")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--choose", action="store_true", help="first choose replay_fraction / continue_fraction on the validation world (seed 501)")
    p.add_argument("--seeds", type=int, default=1, help="training seeds of the reported stream (default 1)")
    p.add_argument("--frames", type=int, help="frames a traversal (default 160; --quick 40)")
    p.add_argument("--steps-per-epoch", type=int, default=0, help="train.steps_per_epoch (default 0: one pass a epoch; cpu_small.yaml's own is 16)")
    p.add_argument("--quick", action="store_true", help="a smoke run of a minute or two, written to the work folder")
    p.add_argument(
        "--keep",
        type=Path,
        help="work folder to keep (routes, worlds, commands.log); default: a temporary one; with --rerender, the kept folder of that run (R@1 at chance from its versions, where the .json predates it)",
    )
    p.add_argument("--rerender", type=Path, metavar="JSON", help="train nothing: rewrite the report from the .json of an earlier run")
    p.add_argument("--out", type=Path, help="folder of incremental.md / .json (default: reports/bench; --quick: the work folder)")
    args = p.parse_args()
    command = "python benchmarks/incremental.py" + "".join(f" {a}" for a in sys.argv[1:])
    if args.rerender:
        data = json.loads(args.rerender.read_text())
        result = {k: v for k, v in data.items() if k not in ("analysis", "choice", "machine")}
        if args.keep:
            add_chance(result, args.keep)
        analysis = analyse(result)
        body = render(result, analysis, stored_choice(data["choice"]) if data.get("choice") else None)
        write("incremental", TITLE, body, {**data, "analysis": numbers(analysis)}, folder=args.out or args.rerender.parent)
        return
    t_start = time.perf_counter()
    if args.quick:
        quick = (
            "data.image_size=[64,64]",
            "crops.global_size=64",
            "crops.local_size=32",
            "train.epochs=2",
            "optim.warmup_epochs=0",
            "train.batch_ret=8",
            "train.batch_dist=4",
        )
        plan = Plan(args.frames or 40, 64, args.steps_per_epoch, tuple(range(args.seeds)), quick, replay=(0.25,), cont=(0.25, 0.34))
    else:
        plan = Plan(args.frames or 160, 224, args.steps_per_epoch, tuple(range(args.seeds)), ())
    work = args.keep or Path(tempfile.mkdtemp(prefix="incremental-"))
    work.mkdir(parents=True, exist_ok=True)
    out = args.out or (work / "report" if args.quick else BENCH)
    out.mkdir(parents=True, exist_ok=True)
    run = Runner(work)
    schema = load_config().train
    try:
        previous = out / "incremental.json"
        choice = None
        if args.choose:
            choice = choose_defaults(run, work, plan, command)
            replay, cont = choice["chosen"]["replay_fraction"], choice["chosen"]["continue_fraction"]
            note = "chosen on the validation world" + (", not yet the schema's" if choice["differs"] else ", the schema's values")
        else:
            if previous.is_file():
                choice = json.loads(previous.read_text()).get("choice")
            replay, cont = schema.replay_fraction, schema.continue_fraction
            note = "the schema's values"
        t_report = time.perf_counter()
        world = render_world(run, work / "world", WORLD_SEED, plan, STREAM)
        steps = stream(run, work, world, plan, replay, cont)
        wall = time.perf_counter() - t_start
        cfg = schedule(plan)
        result = {
            "command": command,
            "wall_s": wall,
            "wall_s_report": time.perf_counter() - t_report,
            "world_seed": WORLD_SEED,
            "frames": plan.frames,
            "render_size": plan.render_size,
            "stream": list(STREAM),
            "seeds": list(plan.seeds),
            "settings": {
                "config": str(CONFIG.relative_to(ROOT)) + f" data.splits=[{','.join(f'{x:g}' for x in SPLITS)}]" + "".join(f" {o}" for o in plan.extra),
                "weights": str(WEIGHTS.relative_to(ROOT)),
                "epochs": cfg.train.epochs,
                "image_size": cfg.data.image_size[0],
                "steps_per_epoch": cfg.train.steps_per_epoch,
                "replay_fraction": replay,
                "continue_fraction": cont,
                "continue_epochs": continue_epochs(cfg.train.epochs, cont),
                "defaults_note": note,
                "gate_margin": cfg.eval.gate_margin,
            },
            "steps": steps,
            "notes": [
                f"Caveat: `adapt route adapt ROUTE configs/cpu_small.yaml` continues for all {cfg.train.epochs} epochs, since the file sets "
                "`train.epochs` and `route adapt` shortens a continuation only when train.epochs is not the user's; this "
                "benchmark passes the continuation's epochs itself (see the script's docstring)."
            ],
        }
        atomic_write_json(work / "result.json", {**result, "choice": choice})
        analysis = analyse(result)
        body = render(result, analysis, stored_choice(choice) if choice else None)
        data = {**result, "analysis": numbers(analysis), "choice": choice, "machine": machine()}
        write("incremental", TITLE, body, data, folder=out)
    except BaseException:
        print(f"work folder kept: {work}", file=sys.stderr)
        raise
    if args.keep is None and not args.quick:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"work folder kept: {work}")


if __name__ == "__main__":
    main()
