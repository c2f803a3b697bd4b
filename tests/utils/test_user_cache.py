"""Caches go to the user's cache dir ($ADAPT_CACHE, else $XDG_CACHE_HOME/adapt, else ~/.cache/adapt)."""

from __future__ import annotations

from pathlib import Path

import pytest

from adapt.commands.build import extract_options
from adapt.config import load_config
from adapt.utils.paths import cache_dir, user_cache


@pytest.mark.parametrize(
    "adapt_cache, xdg, expected",
    [
        ("/x/mine", "/x/xdg", "/x/mine/descriptors"),
        (None, "/x/xdg", "/x/xdg/adapt/descriptors"),
        (None, None, "HOME/.cache/adapt/descriptors"),
        ("", "", "HOME/.cache/adapt/descriptors"),
    ],
)
def test_user_cache_follows_adapt_cache_then_xdg_then_home(monkeypatch, tmp_path, adapt_cache, xdg, expected):
    monkeypatch.setenv("HOME", str(tmp_path))
    for key, value in (("ADAPT_CACHE", adapt_cache), ("XDG_CACHE_HOME", xdg)):
        if value is None:
            monkeypatch.delenv(key, raising=False)
        else:
            monkeypatch.setenv(key, value)
    assert user_cache("descriptors") == Path(expected.replace("HOME", str(tmp_path)))


def test_tests_never_write_to_the_real_home(tmp_path):
    assert user_cache() == tmp_path / "adapt-cache"


def test_cache_dir_values():
    assert cache_dir("auto", "features") == str(user_cache("features"))
    assert cache_dir("", "features") is None
    assert cache_dir("cache/mine", "features") == "cache/mine"


def test_the_descriptor_cache_defaults_to_the_user_cache(tmp_path):
    cfg = load_config()
    assert cfg.cache.descriptors_dir == "auto" and cfg.cache.features_dir == "auto"
    assert extract_options(cfg).cache_dir == str(tmp_path / "adapt-cache" / "descriptors")
    assert extract_options(load_config(None, ["cache.descriptors_dir="])).cache_dir is None
