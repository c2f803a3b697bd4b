"""Every command takes its flags anywhere among its positionals."""

import argparse

import pytest

from adapt.cli import build_parser

# per leaf command: a command line with a flag between positionals (config show and data show
# have none of their own), and what it must parse to
INTERMIXED = {
    ("eval",): (["eval", "c.yaml", "a.b=1", "--overwrite", "d.e=2"], {"config": "c.yaml", "overrides": ["a.b=1", "d.e=2"], "overwrite": True}),
    ("train",): (["train", "c.yaml", "a=1", "--resume", "R", "b=2"], {"overrides": ["a=1", "b=2"], "resume": "R"}),
    ("pretrain",): (["pretrain", "c.yaml", "a=1", "--report-only", "b=2"], {"overrides": ["a=1", "b=2"], "report_only": True}),
    ("config", "show"): (["config", "show", "c.yaml", "a=1", "b=2"], {"overrides": ["a=1", "b=2"]}),
    ("data", "show"): (["data", "show", "c.yaml", "a=1", "b=2"], {"overrides": ["a=1", "b=2"]}),
    ("synth",): (["synth", "--out", "o", "corpus", "--seeds", "1000-1001"], {"what": "corpus", "out": "o", "seeds": "1000-1001"}),
    ("report",): (["report", "r1", "--out", "o", "r2"], {"runs": ["r1", "r2"], "out": "o"}),
    ("grid",): (["grid", "--dry-run", "g.yaml", "--only", "a*"], {"grid": "g.yaml", "dry_run": True, "only": "a*"}),
    ("inspect",): (["inspect", "r1", "--top-k", "3", "r2"], {"runs": ["r1", "r2"], "top_k": 3}),
    ("route", "ingest"): (["route", "ingest", "a.mcap", "--route", "x", "b.bag"], {"sources": ["a.mcap", "b.bag"], "route": "x"}),
    ("route", "adapt"): (["route", "adapt", "x", "c.yaml", "a=1", "--root", "R", "b=2"], {"name": "x", "overrides": ["a=1", "b=2"], "root": "R"}),
    ("route", "map"): (["route", "map", "--traversal", "t", "x", "--root", "R"], {"name": "x", "traversal": "t", "root": "R"}),
    ("route", "localize"): (["route", "localize", "x", "q1.jpg", "-k", "2", "q2.jpg"], {"queries": ["q1.jpg", "q2.jpg"], "top_k": 2}),
    ("route", "eval"): (["route", "eval", "--query", "a", "x", "--database", "b"], {"name": "x", "query": "a", "database": "b"}),
    ("route", "models"): (["route", "models", "--root", "R", "x"], {"name": "x", "root": "R"}),
    ("route", "show"): (["route", "show", "--root", "R", "x"], {"name": "x", "root": "R"}),
    ("route", "use"): (["route", "use", "x", "--root", "R", "v002"], {"name": "x", "version": "v002", "root": "R"}),
    ("route", "prune"): (["route", "prune", "x", "--keep", "2", "--root", "R"], {"name": "x", "keep": 2, "root": "R"}),
    ("export",): (["export", "--format", "onnx", "run", "--overwrite"], {"source": "run", "format": "onnx", "overwrite": True}),
}


def leaf_commands(parser, path=()):
    sub = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not sub:
        yield path
        return
    for name, child in sub[0].choices.items():
        yield from leaf_commands(child, (*path, name))


def test_every_command_is_covered():
    assert set(leaf_commands(build_parser())) == set(INTERMIXED)


@pytest.mark.parametrize("command", sorted(INTERMIXED), ids=" ".join)
def test_flags_anywhere(command):
    argv, want = INTERMIXED[command]
    args = vars(build_parser().parse_args(argv))
    assert {k: args[k] for k in want} == want


def test_an_unknown_flag_still_fails(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "c.yaml", "--nope", "a=1"])
    assert "unrecognized arguments: --nope" in capsys.readouterr().err
