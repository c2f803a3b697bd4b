"""benchmarks/incremental.py's verdicts, choice and table, from a made-up result (no training)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from adapt.utils.paths import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
report = pytest.importorskip("_incremental_report")

Q = 40


def outcomes(r1: float) -> list[list[float]]:
    """One seed's (1, Q) 0/1 outcomes, ``r1`` of them right, scattered along the route."""
    right = np.zeros(Q)
    right[np.random.default_rng(7).permutation(Q)[: int(round(r1 * Q))]] = 1
    return [right.tolist()]


def arm(steps: int, hits: dict, gate=None) -> dict:
    return {"steps": steps, "steps_total": steps, "epochs": 2, "gates": [gate], "wall_s": [1.0], "hits": hits}


def fake(forget: float = 0.0) -> dict:
    stream = ["day", "day_offset", "night", "late_afternoon"]
    first = arm(40, {"day.odd": outcomes(0.9)})
    steps = [{"drives": ["day"], "new": "day", "shared": True, "arms": {"incremental": first, "full": first}}]
    passed = {"passed": True, "worse": [], "conditions": {"day_offset": {"delta": 0.0}}}
    for k in range(2, 5):
        conds = stream[1:k]
        inc = {c: outcomes(0.5 - (forget if c != stream[k - 1] else 0.0)) for c in conds}
        full = {c: outcomes(0.5) for c in conds}
        steps.append({"drives": stream[:k], "new": stream[k - 1], "arms": {"incremental": arm(20, inc, passed), "full": arm(84 * (k - 1), full)}})
    settings = {
        "config": "configs/cpu_small.yaml",
        "weights": "w.safetensors",
        "epochs": 4,
        "steps_per_epoch": 0,
        "replay_fraction": 0.25,
        "continue_fraction": 0.34,
        "continue_epochs": 2,
        "defaults_note": "the schema's values",
        "gate_margin": 0.02,
    }
    return {
        "command": "python benchmarks/incremental.py",
        "wall_s": 600.0,
        "wall_s_report": 500.0,
        "world_seed": 0,
        "frames": 150,
        "render_size": 224,
        "stream": stream,
        "seeds": [0],
        "settings": settings,
        "steps": steps,
    }


def test_the_targets_and_the_table_from_a_made_up_stream():
    result = fake()
    analysis = report.analyse(result)
    # equal outcomes: Δ 0, but a few dozen queries cannot show it is within 0.02
    assert analysis["targets"]["close"]["verdict"] == "inconclusive"
    assert analysis["targets"]["steps"]["verdict"] == "met" and analysis["steps"][1]["share"] == 20 / 84
    row = analysis["steps"][2]
    assert list(row["forgetting"]["incremental"]) == ["day_offset"] and row["forgetting"]["incremental"]["day_offset"][0].delta == 0
    body = report.render(result, analysis, None)
    assert "| 1 | day | both (shared) | self-check 0.900 [" in body
    assert "| 3 | night | day_offset | 0.500 -> 0.500 | +0.000 [" in body
    assert "one training seed" in body and "Not chosen" in body
    # a forgetting far beyond the margin, on every query that was right: not met
    worse = fake(forget=0.5)
    worse["steps"][1]["arms"]["incremental"]["steps"] = 30  # over a third of 84
    targets = report.analyse(worse)["targets"]
    assert targets["forgetting"]["verdict"] == "not met" and targets["close"]["verdict"] == "not met" and targets["steps"]["verdict"] == "not met"


def test_the_choice_keeps_the_schema_values_unless_beaten_beyond_noise():
    full = outcomes(0.6)[0]

    def cand(r, c, steps, r1):
        return {"replay_fraction": r, "continue_fraction": c, "epochs": 2, "steps": steps, "full_steps": 84, "hits": outcomes(r1)[0]}

    default = {"replay_fraction": 0.25, "continue_fraction": 0.34, "full_hits": full}
    close = [cand(0.25, 0.34, 26, 0.55), cand(0.5, 0.34, 27, 0.6), cand(0.1, 0.5, 90, 1.0)]
    picked = report.choose(close, default)
    assert picked["chosen"] == {"replay_fraction": 0.25, "continue_fraction": 0.34} and "no eligible candidate beats" in picked["why"]
    far = [cand(0.25, 0.34, 26, 0.2), cand(0.5, 0.34, 27, 0.9)]
    assert report.choose(far, default)["chosen"] == {"replay_fraction": 0.5, "continue_fraction": 0.34}
    over = [cand(0.25, 0.34, 40, 0.9), cand(0.1, 0.25, 13, 0.3)]
    picked = report.choose(over, default)
    assert picked["chosen"] == {"replay_fraction": 0.1, "continue_fraction": 0.25} and "exceed" in picked["why"]
    stored = report.stored_choice(report.serialisable_choice({**picked, "command": "c"}))
    assert stored["rows"][1]["vs_full"].ci()[0] < 0


def test_a_single_query_has_no_interval():
    e = report.r1_effect([[1.0]])
    assert e.delta == 1.0 and report.at_least(e, -0.02) == "inconclusive" and report._ci(e) == "1.000 (n = 1)"


def test_chance_is_a_row_and_a_condition_at_chance_is_said_to_be(tmp_path):
    result = fake()
    body = report.render(result, report.analyse(result), None)
    assert "at chance" not in body  # a result recorded before chance was: no row, no claim
    # night's R@1 (0.5 here) within chance's range, day_offset's and late_afternoon's above it
    for step in result["steps"]:
        for a in step["arms"].values():
            a["chance"] = {"day_offset": [0.1, 0.2], "night": [0.3, 0.6], "late_afternoon": [0.1, 0.2]}
    body = report.render(result, report.analyse(result), None)
    assert "| R@1 at chance (random retrieval: mean, upper end of its 95 % range) | 0.100 (up to 0.200) | 0.300 (up to 0.600) |" in body
    assert "On night, every version's R@1 lies within the range of chance" in body
    # read from a version's metrics.json as adapt writes it
    (tmp_path / "metrics.json").write_text('{"queries": {"night": {"R@1": 0.1, "chance": {"R@1": 0.088885, "R@1 band": 0.152427}}}}')
    assert report.chance_of(tmp_path / "metrics.json") == {"night": [0.088885, 0.152427]}
