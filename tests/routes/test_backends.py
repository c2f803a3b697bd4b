"""What runs adapt.Localizer's network and on how many threads: torch's count set for each
call and the caller's restored, the route's default, and an export folder given by its path."""

from __future__ import annotations

import re

import pytest
import torch

import adapt
from adapt.cli import main
from adapt.config import load_config, to_yaml
from adapt.errors import BadImageError, ConfigError, DataError
from tests.routes.test_localizer import make_route


@pytest.fixture
def route(tmp_path):
    return make_route(tmp_path)


def test_threads_hold_for_each_call_and_the_callers_count_comes_back(route, tmp_path):
    """torch's thread count is the process's: a robot's other torch work must find its own
    setting again after every call, a failed one too."""
    store, _ = route
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        loc = adapt.Localizer(store.dir)
        seen = []
        describe = loc.model.describe
        loc.model.describe = lambda batch: (seen.append(torch.get_num_threads()), describe(batch))[1]
        assert loc.threads == 1  # runtime.localize_threads
        loc.localize(frames[:2])
        loc.step(frames[0])
        assert seen == [1, 1] and torch.get_num_threads() == 3
        bad = tmp_path / "broken.jpg"
        bad.write_bytes(b"not a jpeg")
        with pytest.raises(BadImageError):
            loc.step(bad)
        assert torch.get_num_threads() == 3
        two = adapt.Localizer(store.dir, model=loc.model, threads=2)
        seen.clear()
        two.localize(frames[0])
        assert seen == [2] and torch.get_num_threads() == 3
        # the route's config sets the default
        cfg_file = store.model_dir / "config.yaml"
        cfg_file.write_text(to_yaml(load_config(cfg_file, ["runtime.localize_threads=2"])))
        assert adapt.Localizer(store.dir).threads == 2
    finally:
        torch.set_num_threads(before)
    for bad_count in (0, 1.5, True):
        with pytest.raises(ConfigError, match=rf"threads: must be an integer >= 1, got {bad_count!r}"):
            adapt.Localizer(store.dir, threads=bad_count)


def test_a_path_to_an_export_runs_it_and_a_wrong_one_is_named(route, tmp_path, capsys):
    store, _ = route
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match=rf"^model={re.escape(str(tmp_path / 'nope'))}: no such folder; expected an `adapt export` folder"):
        adapt.Localizer(store.dir, model=str(tmp_path / "nope"))
    with pytest.raises(DataError, match=rf"^{re.escape(str(empty))}: not an adapt export \(no model.json\)"):
        adapt.Localizer(store.dir, model=empty)
    with pytest.raises(ConfigError, match="^model: a int has no transform, describe, checkpoint_sha1"):
        adapt.Localizer(store.dir, model=42)
    frame = str(sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))[3])
    args = ["route", "localize", "campus", frame, "--root", str(store.root), "--model", str(tmp_path / "nope")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"adapt: error: model={tmp_path / 'nope'}: no such folder")
    pytest.importorskip("openvino", reason="openvino is in the [deploy] extra")
    from adapt.commands.export import export_model
    from adapt.deploy.runtime import ExportedModel
    from adapt.routes.adaptation import export_source

    folder, _ = export_model(export_source(store.name, store.root), "openvino")
    loc = adapt.Localizer(store.dir, model=str(folder), threads=1)
    assert isinstance(loc.model, ExportedModel) and loc.model._run.compiled.get_property("INFERENCE_NUM_THREADS") == 1
    assert [m[0]["id"] for m in loc.localize(sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))[:4], top_k=1)] == [0, 1, 2, 3]
