"""Every shipped grid row's labels agree with the config its cells resolve to: a row that says
DoRA distils with DoRA, a frozen head trains with its backbone frozen, and so on."""

import re
from pathlib import Path

import pytest

from adapt.commands.grid import load_grid
from adapt.utils.paths import REPO_ROOT

GRIDS = sorted((REPO_ROOT / "configs" / "grids").glob("*.yaml"))
DISTILLING = ("backbone", "joint", "two_stage")


def label_problems(labels: dict, cfg) -> list[str]:
    """What the labels claim that the resolved config does not do."""
    t, text = cfg.train, " | ".join(str(v) for k, v in labels.items() if k not in ("dataset", "seed"))
    recipe = " | ".join(str(labels.get(k, "")) for k in ("training", "adaptation"))
    features = str(labels.get("features", ""))
    weights = Path(cfg.model.weights).name
    rules = [
        # the distillation recipe a row names
        (re.search(r"\bDoRA\b", recipe) and t.regime in DISTILLING, t.distill == "dora", "names DoRA distillation"),
        ("temporal DINO" in text, t.distill == "temporal_dino", "names temporal DINO"),
        (re.search(r"image DINO|\(DINO\)", recipe), t.distill == "dino", "names image DINO"),
        # the backbone a row starts from
        (re.search(r"\bDoRA\b", features), weights == "dora_vits16_wt_venice.pth", "names the DoRA backbone"),
        (re.search(r"\bDINOv2\b", features, re.I), "dinov2" in cfg.model.backbone, "names DINOv2"),
        (re.fullmatch(r"DINO", features), cfg.model.backbone.endswith(".dino"), "names DINO ViT-S/16"),
        ("random init" in text, cfg.model.weights == "none", "names random init"),
        # the head
        ("CriSALAD" in text, cfg.head.name == "crisalad", "names CriSALAD"),
        (re.search(r"(?<!Cri)SALAD", text) and "CriSALAD" not in text, cfg.head.name == "salad", "names SALAD"),
        (re.search(r"\bGeM\b", str(labels.get("aggregation", features))), cfg.head.name == "gem", "names GeM"),
        # what trains
        (re.search(r"\bfrozen\b|SALAD only", text), t.regime in ("head", "two_stage"), "names a frozen backbone"),
        (re.search(r"\bjoint\b", text), t.regime == "joint", "names joint training"),
        (labels.get("adaptation") == "none", t.regime == "none", "names no adaptation"),
        (re.search(r"in-context", recipe), t.regime != "none", "names in-context training"),
        (re.search(r"low-light|\+ aug\.", text), cfg.lowlight.enabled, "names low-light augmentation"),
        (re.search(r"± ?3", text), cfg.infonce.pos_window == 3, "names a ±3 window"),
    ]
    return [f"{what} ({text})" for applies, holds, what in rules if applies and not holds]


@pytest.mark.parametrize("path", GRIDS, ids=[p.stem for p in GRIDS])
def test_every_row_runs_what_its_labels_name(path):
    grid = load_grid(path)
    problems = {c.id: p for c in grid.cells if (p := label_problems(c.labels, c.cfg))}
    assert not problems, problems


def test_the_check_catches_a_label_that_lies():
    grid = load_grid(REPO_ROOT / "configs" / "grids" / "study.yaml")
    cell = next(c for c in grid.cells if c.id.startswith("synth__gem_video__"))
    lying = {**cell.labels, "adaptation": "in-context video (DoRA)"}
    assert label_problems(lying, cell.cfg) == [f"names DoRA distillation ({' | '.join(str(v) for k, v in lying.items() if k not in ('dataset', 'seed'))})"]
    frozen = next(c for c in grid.cells if c.id.startswith("synth__salad_frozen__"))
    assert label_problems({**frozen.labels, "aggregation": "SALAD (joint)"}, frozen.cfg)


def test_the_study_report_names_its_comparisons_for_what_their_cells_run():
    # a comparison's text names its sides (e.g. "in-context GeM (temporal DINO)"): each side's
    # cells must run what the text says, by the rules above applied to the text
    from adapt.reports.study_report import FINDINGS

    grids = {
        "target": load_grid(REPO_ROOT / "configs" / "grids" / "study.yaml"),
        "gardens_point": load_grid(REPO_ROOT / "configs" / "grids" / "study_gardens_point.yaml"),
    }
    problems = []
    for finding in FINDINGS:
        for c in finding.comparisons:
            sides = c.text.split(" vs ")
            # "A, B vs C distillation" compares two recipes of one model: each side names its recipe
            if "," in sides[0] and len(sides) == 2:
                model, first = sides[0].rsplit(", ", 1)
                sides = [f"{model} ({first})", f"{model} ({sides[1].removesuffix(' distillation').removesuffix(', GP')})"]
            for parts, side in zip((c.a, c.b), sides):
                side = side.removesuffix(", GP")
                for cell in grids[c.grid].cells:
                    if all(p in cell.id.split("__") for p in parts):
                        labels = {"adaptation": side, "training": side}
                        problems += [f"{c.text}: {p}" for p in label_problems(labels, cell.cfg)]
    assert not problems, problems
