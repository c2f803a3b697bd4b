"""A route that grows: each adaptation a new version, the active one switched atomically, maps
per version, continuation from the active version, the gate, prune, and today's layout read
and migrated."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import timm
import torch
from safetensors.torch import save_file

import adapt.routes.gate
from adapt.cli import main
from adapt.errors import ConfigError, DataError
from adapt.routes import versions
from adapt.routes.adaptation import adapt_route
from adapt.routes.ingest import ingest
from adapt.routes.localizer import Localizer
from adapt.routes.manage import prune, use_version
from adapt.routes.mapping import build_map, map_names
from adapt.routes.store import RouteStore
from adapt.training.distributed import World
from adapt.utils.lock import Busy
from tests.conftest import place_image, write_image
from tests.routes.conftest import TINY_ROUTE

FRAMES = 24
# a continuation runs 2 of the default 20 epochs; an adaptation from the start, FIRST, 3
TINY = [*(o for o in TINY_ROUTE if not o.startswith("train.epochs=")), "train.steps_per_epoch=1", "train.continue_fraction=0.1"]
TINY += ["optim.warmup_epochs=0", "infonce.pos_window=2", "data.window=2"]
FIRST = [*TINY, "train.epochs=3"]


def recording(tmp_path, seed: int, frames: int = FRAMES, size=(32, 32)):
    folder = tmp_path / f"drive{seed}"
    for i in range(frames):
        write_image(folder / f"{i:06d}.jpg", place_image(i, size=size, seed=seed))
    return folder


def hits(values):
    """A gate stand-in: fixed per-query R@1 outcomes per condition."""
    return lambda *a, **k: {name: np.asarray(v, float) for name, v in values.items()}


@pytest.fixture(scope="module")
def grown_once(tmp_path_factory):
    """A route of two drives adapted once (v001, promoted), then a third drive ingested; built
    once, since every adaptation costs seconds, and never written to (``grown`` copies it)."""
    root = tmp_path_factory.mktemp("grown")
    store = RouteStore(root / "routes", "r")
    ingest(store, [recording(root, 0), recording(root, 1)])
    first = adapt_route(store, None, FIRST, promote=True)
    assert first.trained and first.version == "v001" and first.active == "v001"
    ingest(store, [recording(root, 2)])
    return store


@pytest.fixture
def grown(grown_once, tmp_path):
    """A copy of ``grown_once``'s route of this test's own: the route is all in its folder (the
    configs of its versions name the template's folder, which nothing here writes)."""
    shutil.copytree(grown_once.root, tmp_path / "routes", symlinks=True)
    return RouteStore(tmp_path / "routes", "r")


def test_each_adaptation_is_a_new_version_and_continues_from_the_active_one(grown):
    store = grown
    v1 = versions.get(store, "v001")
    assert (v1.dir / "model.pt").is_file() and (v1.dir / "state.pt").is_file() and not (v1.dir / "checkpoints").exists()
    base = versions.get(store, "v000").info()
    assert base["off_the_shelf"] and not (versions.get(store, "v000").dir / "model.pt").exists()
    assert set(base["metrics"]) == {"drive1"}  # measured by v001's gate
    sha1 = (v1.dir / "model.pt").read_bytes()
    second = adapt_route(store, None, TINY, promote=True)
    assert second.version == "v002" and second.active == "v002"
    assert (v1.dir / "model.pt").read_bytes() == sha1  # nothing overwritten
    info = versions.get(store, "v002").info()
    assert info["parent"] == "v001" and info["new_traversals"] == ["drive2"]
    assert list(info["traversals"]) == ["drive0", "drive1", "drive2"] and info["traversals"]["drive2"] == store.meta("drive2")["fingerprint"]
    cfg = (versions.get(store, "v002").dir / "config.yaml").read_text()
    # from v001's state, the seen drives replayed, a third of the epochs
    assert str((v1.dir / "state.pt").resolve()) in cfg and "\n  epochs: 2\n" in cfg and "replay:\n  - drive0\n  - drive1" in cfg
    assert 0 < info["steps"] < versions.get(store, "v001").info()["steps"]
    assert info["steps_total"] == info["steps"] + versions.get(store, "v001").info()["steps"]
    assert set(info["metrics"]) == {"drive1", "drive2"} and info["gate"]["passed"] in (True, False)
    # up to date: nothing new to continue on
    again = adapt_route(store, None, TINY)
    assert not again.trained and again.version == "v002"
    assert json.loads((versions.models_dir(store) / "active.json").read_text())["version"] == "v002"
    assert not any(store.runs_dir.iterdir())


def test_the_gate_keeps_the_parent_when_a_condition_gets_worse(grown, monkeypatch, capsys):
    store = grown
    calls = iter([hits({"drive1": [1] * 10, "drive2": [1, 0] * 5}), hits({"drive1": [1] * 7 + [0] * 3, "drive2": [1, 0] * 5})])
    monkeypatch.setattr(adapt.routes.gate, "first_hits", lambda *a, **k: next(calls)(*a))
    done = adapt_route(store, None, TINY)
    out = capsys.readouterr().out
    assert done.version == "v002" and done.active == "v001" and versions.active_name(store) == "v001"
    assert "gate: v002 is worse than v001 by more than 0.02 R@1 on drive1 R@1 1.000 -> 0.700 (-0.300 [" in out
    assert "v001 stays active" in out and "adapt route use r v002" in out
    verdict = versions.get(store, "v002").info()["gate"]
    assert verdict["worse"] == ["drive1"] and not verdict["passed"] and verdict["conditions"]["drive2"]["delta"] == 0
    assert verdict["conditions"]["drive1"]["ci"][0] < -0.3 < verdict["conditions"]["drive1"]["ci"][1]


def test_the_gate_promotes_a_better_version_and_promote_overrides(grown, monkeypatch, capsys):
    store = grown
    calls = iter([hits({"drive1": [0, 1] * 5, "drive2": [0] * 10}), hits({"drive1": [1] * 10, "drive2": [0, 1] * 5})])
    monkeypatch.setattr(adapt.routes.gate, "first_hits", lambda *a, **k: next(calls)(*a))
    assert adapt_route(store, None, TINY).active == "v002"
    assert "gate: v002 loses no more than 0.02 R@1" in capsys.readouterr().out
    ingest(store, [recording(store.root.parent, 3)])
    calls = iter([hits({"drive1": [1] * 10}), hits({"drive1": [0] * 10})])
    done = adapt_route(store, None, TINY, promote=True)
    assert done.version == "v003" and done.active == "v003" and "made active all the same (--promote)" in capsys.readouterr().out


def test_use_switches_the_version_and_builds_its_maps(grown, capsys):
    store = grown
    build_map(store, "drive0")
    assert (store.dir / "maps" / "v001" / "drive0" / "map.json").is_file()
    assert use_version(store, "v000") == ["drive0"]
    out = capsys.readouterr().out
    assert "v000: model.pt written from its config" in out and "map 'drive0' for v000: building it" in out
    assert versions.active_name(store) == "v000" and map_names(store) == ["drive0"] and map_names(store, "v001") == ["drive0"]
    frame = store.traversals_dir / "drive1" / "frames" / "000003.jpg"
    with Localizer(store.dir) as on_base, Localizer(store.dir, version="v001") as on_v1:
        assert on_base.version.name == "v000" and on_v1.version.name == "v001"
        assert on_base.model.checkpoint_sha1 != on_v1.model.checkpoint_sha1
        assert on_base.localize([frame])[0] and on_v1.localize([frame])[0]
    with pytest.raises(ConfigError, match=r"route 'r' has no version 'v007'; versions: v000, v001"):
        use_version(store, "v007")
    with pytest.raises(ConfigError, match="no version '../x'"):
        Localizer(store.dir, version="../x")
    assert versions.active_name(store) == "v000"
    assert main(["route", "use", "r", "v9", "--root", str(store.root)]) == 2
    assert "has no version 'v9'; versions: v000, v001" in capsys.readouterr().err
    assert versions.active_name(store) == "v000"


def test_prune_keeps_the_active_version_and_one_a_localiser_holds(grown, monkeypatch, capsys):
    store = grown
    monkeypatch.setattr(adapt.routes.gate, "first_hits", hits({"drive1": [1, 0] * 5, "drive2": [1, 0] * 5}))
    for extra in (3, 4):
        assert adapt_route(store, None, TINY).trained
        ingest(store, [recording(store.root.parent, extra)])
    assert versions.names(store) == ["v000", "v001", "v002", "v003"] and versions.active_name(store) == "v003"
    build_map(store, "drive0", "v001")
    use_version(store, "v001")
    with pytest.raises(ConfigError, match="--keep: must be an integer >= 1"):
        prune(store, 0)
    # as a Localizer of v002 holds it while open
    fd = versions.hold(versions.get(store, "v002"))
    try:
        removed, kept = prune(store, 1)
    finally:
        versions.release(fd)
    assert removed == [] and kept == ["v002"]  # v001 is active, v003 the newest, v002 in use
    assert versions.names(store) == ["v000", "v001", "v002", "v003"]
    assert prune(store, 1) == (["v002"], [])
    assert versions.names(store) == ["v000", "v001", "v003"] and not (store.dir / "models" / "v002").exists()
    use_version(store, "v003")
    assert main(["route", "prune", "r", "--keep", "1", "--root", str(store.root)]) == 0
    assert "removed v001 with their maps" in capsys.readouterr().out
    assert not (store.dir / "maps" / "v001").exists() and versions.names(store) == ["v000", "v003"]
    assert main(["route", "prune", "r", "--keep", "0", "--root", str(store.root)]) == 2
    assert versions.names(store) == ["v000", "v003"] and versions.active_name(store) == "v003"


def test_models_and_show(grown, capsys):
    store = grown
    build_map(store, "drive0")
    assert main(["route", "models", "r", "--root", str(store.root)]) == 0
    out = capsys.readouterr().out
    assert "* v001" in out and "v000" in out and "drive0, drive1" in out and re.search(r"drive1 [01]\.\d{3}", out) and "(* active)" in out
    assert main(["route", "show", "r", "--root", str(store.root)]) == 0
    out = capsys.readouterr().out
    assert "1. drive0: 24 frames" in out and "3. drive2: 24 frames" in out and "active: v001" in out
    assert "drive0: 24 frames; " in out and "last evaluation:" in out and "v001 against v000" in out


def test_a_second_adaptation_of_the_route_is_refused(grown):
    with grown.writer():  # as a running `route adapt` holds it
        # the lock is this process's: take it from another one
        import subprocess
        import sys

        code = f"from adapt.routes.adaptation import adapt_route; from adapt.routes.store import RouteStore; adapt_route(RouteStore({str(grown.root)!r}, 'r'), None, {FIRST!r})"
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode != 0 and "is in use by another adapt command" in run.stderr and Busy.__name__ in run.stderr
    assert versions.names(grown) == ["v000", "v001"] and versions.active_name(grown) == "v001"


def test_a_killed_continuation_never_becomes_active_and_resume_finishes_it(grown, monkeypatch):
    store = grown
    import adapt.routes.growth

    def killed(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(adapt.routes.growth.gate, "run_gate", killed)
    with pytest.raises(KeyboardInterrupt):
        adapt_route(store, None, TINY)
    assert versions.names(store) == ["v000", "v001"] and versions.active_name(store) == "v001"
    assert [p.suffix for p in store.runs_dir.iterdir()].count(".json") == 1
    monkeypatch.undo()
    ingest(store, [recording(store.root.parent, 5)])  # something new meanwhile: --resume still finishes the old run
    done = adapt_route(store, None, [], resume=True, promote=True)
    assert done.trained and done.version == "v002" and list(versions.get(store, "v002").info()["traversals"]) == ["drive0", "drive1", "drive2"]
    with pytest.raises(DataError, match="no interrupted adaptation to resume"):
        adapt_route(store, None, [], resume=True)


def test_a_kill_while_the_run_becomes_a_version_is_resumed_without_training_again(grown, monkeypatch, capsys):
    # killed in _finish_run, before version.json: the resume state is still there
    store = grown
    monkeypatch.setattr(adapt.routes.gate, "first_hits", hits({"drive1": [1, 0] * 5, "drive2": [1, 0] * 5}))
    monkeypatch.setattr(versions, "write_info", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        adapt_route(store, None, TINY)
    (run_dir,) = [p for p in store.runs_dir.iterdir() if p.is_dir()]
    assert (run_dir / "checkpoints" / "last.pt").is_file() and (run_dir / "state.pt").is_file()
    monkeypatch.undo()
    monkeypatch.setattr(adapt.routes.gate, "first_hits", hits({"drive1": [1, 0] * 5, "drive2": [1, 0] * 5}))
    capsys.readouterr()
    done = adapt_route(store, None, [], resume=True, promote=True)
    assert "no step ran in this session" in capsys.readouterr().out  # it trained 2 steps before the kill, none now
    info = versions.get(store, "v002").info()
    assert done.version == done.active == "v002" and info["steps"] == 2 and info["steps_total"] == versions.get(store, "v001").info()["steps"] + 2
    assert not (versions.get(store, "v002").dir / "checkpoints").exists() and not any(store.runs_dir.iterdir())


def killed_in(monkeypatch, module, name: str, version: str = "v002"):
    """``module.name`` raising KeyboardInterrupt once ``version`` is published, as a kill there
    would stop the command (``publish`` first renames, then raises)."""
    real = getattr(module, name)

    def killed(*a, **k):
        if name == "publish":
            real(*a, **k)
            if a[-1].name != version:
                return None
        raise KeyboardInterrupt

    monkeypatch.setattr(module, name, killed)


def journal(store: RouteStore) -> list[dict]:
    return [json.loads(p.read_text()) for p in store.runs_dir.glob("*.json")]


@pytest.mark.parametrize("again", [["--resume"], TINY], ids=["resume", "plain"])
def test_a_kill_between_publish_and_the_switch_is_finished_by_the_next_adapt(grown, monkeypatch, capsys, again):
    store = grown
    monkeypatch.setattr(adapt.routes.gate, "first_hits", hits({"drive1": [1, 0] * 5, "drive2": [1, 0] * 5}))  # no change: passes
    killed_in(monkeypatch, versions, "set_active")
    with pytest.raises(KeyboardInterrupt):
        adapt_route(store, None, TINY)
    monkeypatch.undo()
    assert versions.active_name(store) == "v001" and versions.names(store) == ["v000", "v001", "v002"]
    assert (versions.models_dir(store) / "v002" / "model.pt").is_file() and versions.get(store, "v002").info()["gate"]["passed"]
    assert [(e["publishing"], e["against"], e["activate"]) for e in journal(store)] == [("v002", "v001", True)]
    capsys.readouterr()
    assert main(["route", "adapt", "r", *again, "--root", str(store.root)]) == 0
    out = capsys.readouterr().out.splitlines()
    said = [line for line in out if "interrupted adaptation" in line]
    assert said == ["route 'r': finished the interrupted adaptation: v002 made active (the gate passed; v001 was active)"], out
    assert out[-1].startswith("v002 in ") and out[-1].endswith("is up to date (active: v002)")
    assert versions.active_name(store) == "v002" and versions.names(store) == ["v000", "v001", "v002"]
    assert journal(store) == [] and not any(store.runs_dir.iterdir())
    with pytest.raises(DataError, match="no interrupted adaptation to resume"):
        adapt_route(store, None, [], resume=True)


def test_a_kill_after_a_failed_gate_keeps_the_parent_and_a_rerun_names_the_version(grown, monkeypatch, capsys):
    store = grown
    calls = iter([hits({"drive1": [1] * 10, "drive2": [1] * 10}), hits({"drive1": [0] * 10, "drive2": [1] * 10})])
    monkeypatch.setattr(adapt.routes.gate, "first_hits", lambda *a, **k: next(calls)(*a))
    killed_in(monkeypatch, RouteStore, "publish")
    with pytest.raises(KeyboardInterrupt):
        adapt_route(store, None, TINY)
    monkeypatch.undo()
    assert versions.active_name(store) == "v001" and (versions.models_dir(store) / "v002" / "version.json").is_file()
    assert not versions.get(store, "v002").info()["gate"]["passed"]
    assert [(e["publishing"], e["activate"]) for e in journal(store)] == [("v002", False)]
    assert set(versions.get(store, "v001").info()["metrics"]) == {"drive1"}  # the gate's parent R@1 not recorded yet
    capsys.readouterr()
    assert main(["route", "adapt", "r", "--resume", "--root", str(store.root)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line for line in out if "interrupted" in line] == [
        "route 'r': finished the interrupted adaptation: v002 kept, v001 stays active (the gate failed); `adapt route use r v002` makes v002 active"
    ]
    assert versions.active_name(store) == "v001" and journal(store) == []
    assert set(versions.get(store, "v001").info()["metrics"]) == {"drive1", "drive2"}
    # the same adaptation again: v002 is there, not active, and nothing says it should be
    assert main(["route", "adapt", "r", *TINY, "--root", str(store.root)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "v002 was adapted from this config and these traversals already, but v001 is active; `adapt route use r v002` makes v002 active"
    assert len(out) == 2 and out[1].endswith("is up to date (active: v001)")
    assert versions.active_name(store) == "v001" and versions.names(store) == ["v000", "v001", "v002"]


def test_a_version_chosen_by_hand_after_the_kill_stays_active(grown, monkeypatch, capsys):
    store = grown
    monkeypatch.setattr(adapt.routes.gate, "first_hits", hits({"drive1": [1, 0] * 5, "drive2": [1, 0] * 5}))
    killed_in(monkeypatch, versions, "set_active")
    with pytest.raises(KeyboardInterrupt):
        adapt_route(store, None, TINY, promote=True)
    monkeypatch.undo()
    # as if killed a step earlier, after the decision was written and before the rename
    (key,) = [e["key"] for e in journal(store)]
    shutil.move(versions.models_dir(store) / "v002", store.runs_dir / key)
    assert versions.names(store) == ["v000", "v001"]
    assert main(["route", "use", "r", "v000", "--root", str(store.root)]) == 0
    capsys.readouterr()
    assert main(["route", "adapt", "r", "--resume", "--root", str(store.root)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line for line in out if "interrupted" in line] == [
        "route 'r': finished the interrupted adaptation: v002 was to become active, but v000 was made active since and stays; `adapt route use r v002` makes v002 active"
    ]
    assert versions.active_name(store) == "v000" and journal(store) == [] and not any(store.runs_dir.iterdir())
    assert versions.names(store) == ["v000", "v001", "v002"] and versions.get(store, "v002").info()["key"] == key


def test_from_start_trains_every_traversal_from_the_start_weights(grown):
    done = adapt_route(grown, None, FIRST, from_start=True, promote=True)
    info = versions.get(grown, done.version).info()
    cfg = (versions.get(grown, done.version).dir / "config.yaml").read_text()
    assert info["parent"] == "v000" and info["gated_against"] == "v001" and "init_state: ''" in cfg and "replay: []" in cfg


def test_a_route_of_todays_layout_reads_as_v001_and_migrates(grown, capsys):
    store = grown
    # today's layout: model/ and maps/<T>/
    build_map(store, "drive0")
    shutil.move(store.dir / "models" / "v001", store.dir / "model")
    shutil.move(store.dir / "maps" / "v001" / "drive0", store.dir / "maps" / "drive0")
    shutil.rmtree(store.dir / "models")
    shutil.rmtree(store.dir / "maps" / "v001")
    info = json.loads((store.dir / "model" / "version.json").read_text())
    (store.dir / "model" / "route.json").write_text(json.dumps({k: info[k] for k in ("route", "key", "traversals", "evaluation", "checkpoint_sha1")}))
    for name in ("version.json", "state.pt"):
        (store.dir / "model" / name).unlink()
    assert versions.is_legacy(store) and versions.names(store) == ["v001"] and store.model_dir == store.dir / "model"
    with Localizer(store.dir) as loc:
        assert loc.version.name == "v001" and loc.map.traversal == "drive0"
    assert versions.get(store).info()["key"] == info["key"]
    done = adapt_route(store, None, FIRST, promote=True)
    out = capsys.readouterr().out
    assert "model/ moved to models/v001 (active), its maps to maps/v001/" in out
    assert "v001 has no continuation state (state.pt): adapting route 'r' from the start weights" in out
    assert not (store.dir / "model").exists() and (store.dir / "maps" / "v001" / "drive0" / "map.json").is_file()
    assert done.version == "v002" and versions.names(store) == ["v000", "v001", "v002"]
    assert versions.get(store, "v002").info()["parent"] == "v000" and versions.get(store, "v001").info()["migrated"]


def test_start_weights_moved_since_the_last_version_are_one_line_and_nothing_is_lost(tmp_path):
    # a continuation rebuilds the model from the route's config, start weights included, before
    # it loads state.pt: a moved file is said, and once it is back the route goes on
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, img_size=32, dynamic_img_size=True)
    start = tmp_path / "start.safetensors"
    save_file({k: v.contiguous() for k, v in vit.state_dict().items()}, start)
    store = RouteStore(tmp_path / "routes", "r")
    ingest(store, [recording(tmp_path, 0), recording(tmp_path, 1)])
    weights = f"model.weights={start}"
    first = adapt_route(store, None, [*(o for o in FIRST if not o.startswith("model.weights=")), weights], promote=True)
    ingest(store, [recording(tmp_path, 2)])
    start.rename(tmp_path / "moved.safetensors")
    again = [*(o for o in TINY if not o.startswith("model.weights=")), weights]
    with pytest.raises(DataError, match=re.escape(f"model.weights: checkpoint file not found: {start}")) as e:
        adapt_route(store, None, again, promote=True)
    assert "\n" not in str(e.value) and versions.active_name(store) == first.version
    (tmp_path / "moved.safetensors").rename(start)
    second = adapt_route(store, None, again, promote=True)
    assert second.trained and second.version == "v002" and not any((store.dir / "runs").iterdir())


def test_continuation_state_is_loaded_into_student_teacher_and_centre(grown):
    from adapt.commands import build
    from adapt.config import load_config
    from adapt.training.checkpoint import load_continuation

    v1 = versions.get(grown, "v001")
    state = load_continuation(v1.dir / "state.pt")
    cfg = load_config(v1.dir / "config.yaml", [f"train.init_state={v1.dir / 'state.pt'}"])
    run = build.training_run(cfg, torch.device("cpu"), World())
    for k, v in state["student"].items():
        assert torch.equal(run.student.state_dict()[k], v.float()), k
    assert all(torch.equal(run.teacher.state_dict()[k], v.float()) for k, v in state["teacher"].items())
    assert torch.equal(run.student.dino_head.start_center, state["center"])


def test_a_replay_sample_is_evenly_spaced_runs_of_frames():
    from adapt.commands.build.data import replay_sample

    index = replay_sample(100, 0.25, 8)
    runs = np.split(index, np.flatnonzero(np.diff(index) > 1) + 1)
    assert 20 <= len(index) <= 25 and len(runs) == 3 and all(len(r) == 8 for r in runs)
    assert runs[0][0] == 0 and runs[-1][-1] == 99  # from the route's start to its end
    assert list(replay_sample(5, 0.25, 8)) == [0, 1, 2, 3, 4]  # a short block is replayed whole


def test_route_eval_takes_a_version(grown, tmp_path, capsys):
    out = tmp_path / "eval.json"
    argv = ["route", "eval", "r", "--query", "drive1", "--database", "drive0", "--split", "all", "--root", str(grown.root)]
    assert main([*argv, "--version", "v001", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["version"] == "v001" and result["checkpoint_sha1"] == versions.get(grown, "v001").info()["checkpoint_sha1"]
    assert main([*argv, "--version", "v9"]) == 2
    assert "has no version 'v9'; versions: v000, v001" in capsys.readouterr().err
