"""The ``adapt`` command line. Every error the user can fix prints one line and exits 2."""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

from adapt.errors import AdaptError, ConfigError
from adapt.utils.console import is_main_process, notice
from adapt.utils.extras import require_extra, version
from adapt.utils.io import UNWRITABLE, no_space_message, out_of_space, output_files, require_writable, require_writable_file, unwritable_message

SYNTH_TRAVERSALS = "day,day_offset,night"  # the demo target world's traversals
PRESETS_HELP = (
    "CONFIG and GRID may name a shipped preset instead of a file: corridor, datasets/corridor, "
    "grids/demo ('adapt config show NAME' prints one; an unknown name lists them all)"
)


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", help="YAML config (overrides of the defaults), or a preset name, e.g. corridor")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. data.window=2 eval.batch_size=16")


def _overwrite_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true", help="replace a run of another config in the run dir (it moves to RUN_DIR/superseded/)")


def _split_config(args) -> tuple[str | None, list[str]]:
    # ``adapt eval a.b=c`` without a file: the first positional is then an override
    if args.config and "=" in args.config and not Path(args.config).exists():
        return None, [args.config, *args.overrides]
    return args.config, list(args.overrides)


def cmd_config_show(args) -> int:
    from adapt.config import load_config, to_yaml

    path, overrides = _split_config(args)
    print(to_yaml(load_config(path, overrides)), end="")
    return 0


def _block(b) -> str:
    return f"{b.first}-{b.last} ({b.frames})" if b.frames else "empty"


def cmd_data_show(args) -> int:
    from adapt.commands.build import data_summary
    from adapt.config import load_config

    path, overrides = _split_config(args)
    d = load_config(path, overrides).data
    route, traversals, pairs = data_summary(d)
    print(f"route {route.name} ({d.format} at {d.root}); splits {'/'.join(f'{f:g}' for f in d.splits)}")
    for t in traversals:
        print(f"{t.name}: {t.frames} frames, {t.first} .. {t.last}; order: {t.order}")
        step = f"  time step median {t.time_step[0]:.4g}, max {t.time_step[1]:.4g} {t.time_unit}"
        if t.distance_step is not None:
            step += f"; distance step median {t.distance_step[0]:.3g} m, max {t.distance_step[1]:.3g} m"
        print(step)
        blocks = ", ".join(f"{k} {_block(b)}" for k, b in t.blocks.items())
        print(f"  blocks (frame index, count): {blocks}; guard dropped {t.guard_dropped}")
    print("ground truth: queries with at least one true match in the database")
    for p in pairs:
        print(
            f"  {p.query} -> {p.database} ({p.rule}): all {p.coverage:.1%} ({p.covered}/{p.queries}), "
            f"test blocks {p.test_coverage:.1%} ({p.test_covered}/{p.test_queries})"
        )
    return 0


def cmd_eval(args) -> int:
    from adapt.commands.eval import run_eval
    from adapt.config import load_config

    path, overrides = _split_config(args)
    run_dir, _ = run_eval(load_config(path, overrides), args.command_line, overwrite=args.overwrite)
    print(f"results in {run_dir}")
    return 0


def cmd_train(args) -> int:
    from adapt.commands.fit import fit, resume_config
    from adapt.config import load_config

    path, overrides = _split_config(args)
    if args.resume:
        if path or overrides:
            raise ConfigError("--resume RUN_DIR continues a run with its saved config; give no CONFIG or overrides")
        path = resume_config(Path(args.resume))
    run_dir = fit(load_config(path, overrides), args.command_line, overwrite=args.overwrite)
    notice(f"results in {run_dir}")
    return 0


def cmd_pretrain(args) -> int:
    from adapt.commands.fit import resume_config
    from adapt.commands.pretrain import pretrain, report_only
    from adapt.config import load_config

    path, overrides = _split_config(args)
    if args.resume:
        if path or overrides:
            raise ConfigError("--resume RUN_DIR continues a run with its saved config; give no CONFIG or overrides")
        path = resume_config(Path(args.resume))
    cfg = load_config(path, overrides)
    require_extra("plots", "adapt pretrain's monitor and loss plots")
    if args.report_only:
        run_dir = Path(args.resume) if args.resume else Path(cfg.out_dir) / cfg.name
        paths = report_only(cfg, run_dir, args.command_line)
        print(f"reports in {paths[-1].parent}/ ({len(paths)} files)")
        return 0
    run_dir = pretrain(cfg, args.command_line, overwrite=args.overwrite)
    notice(f"run in {run_dir}; checkpoint {cfg.pretrain.export}; reports in {cfg.pretrain.report_dir}/")
    return 0


def cmd_synth(args) -> int:
    from adapt.synth import montage, render_route
    from adapt.synth.export import claim_world_dir

    _check_synth_args(args)
    if args.what == "corpus":
        return _synth_corpus(args)
    if args.seeds is not None:
        raise ConfigError("--seeds is for 'adapt synth corpus'; one world takes --seed")
    if args.seed < 0:
        raise ConfigError(f"--seed: must be >= 0, got {args.seed}")
    traversals = tuple(t.strip() for t in args.traversals.split(",") if t.strip())
    if not traversals:
        raise ConfigError(f"--traversals: no traversal named in '{args.traversals}' (e.g. {SYNTH_TRAVERSALS})")
    frames = 300 if args.frames is None else args.frames
    size = (224, 224) if args.size is None else (args.size, args.size)
    claim_world_dir(args.out, args.seed, frames, traversals, size, overwrite=args.overwrite)
    render_route(args.out, seed=args.seed, frames=frames, traversals=traversals, image_size=size)
    if args.montage:
        montage(args.out, args.montage)
        print(f"montage in {args.montage}")
    print(f"world in {args.out}")
    return 0


def _check_synth_args(args) -> None:
    """What both world and corpus take: a folder to write, and sizes that render something."""
    from adapt.config.schema import MAX_IMAGE_SIDE

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ConfigError(f"--out: {args.out} is a file, not a folder")
    if args.frames is not None and args.frames < 2:
        raise ConfigError(f"--frames: a traversal needs at least 2 frames, got {args.frames}")
    if args.size is not None and not 8 <= args.size <= MAX_IMAGE_SIDE:
        raise ConfigError(f"--size: frames must be 8 to {MAX_IMAGE_SIDE} pixels square, got {args.size}")
    require_writable(args.out, "--out")
    if args.montage:
        require_writable_file(args.montage, "--montage")


def _synth_corpus(args) -> int:
    from adapt.synth.corpus import corpus_montage, parse_seeds, render_corpus

    if args.seed != 0 or args.traversals != SYNTH_TRAVERSALS:
        raise ConfigError("'adapt synth corpus' draws each route's world and conditions from --seeds; drop --seed/--traversals")
    if args.overwrite:
        raise ConfigError("--overwrite is for one world; 'adapt synth corpus' replaces only the route folders it wrote itself")
    seeds = parse_seeds(args.seeds if args.seeds is not None else "1000-1199")
    size = args.size or 224
    dirs = render_corpus(args.out, seeds, frames_per_route=args.frames or 120, image_size=(size, size))
    if args.montage:
        corpus_montage(args.out, args.montage)
        print(f"montage in {args.montage}")
    print(f"corpus of {len(seeds)} routes, {len(dirs)} traversals in {args.out} (see corpus.json)")
    return 0


def cmd_report(args) -> int:
    from adapt.reports.tables import recall_rows, recall_title, write_table

    require_writable_file(args.out, "--out")  # a folder, or no name at all
    for path in output_files(args.out, ".md", ".csv"):
        require_writable_file(path, "--out")
    df = recall_rows([Path(r) for r in args.runs])
    md, csv = write_table(df, args.out, shlex.join(args.command_line), args.title or recall_title(df))
    print(md.read_text())
    print(f"tables in {md} and {csv}")
    return 0


def cmd_grid(args) -> int:
    from adapt.commands.fit import fit
    from adapt.commands.grid import find_cell, load_grid, run_grid, select_cells, show_cell
    from adapt.commands.start import pick_start
    from adapt.reports.paper_tables import write_reports

    start = pick_start(args.start) if args.start else ""
    grid = load_grid(args.grid, args.set or (), start)
    if args.show:
        print(show_cell(grid, find_cell(grid, args.show)), end="")
        return 0
    if args.status:
        from adapt.commands.grid.launchers import status_report

        print(status_report(grid, select_cells(grid, args.only)), end="")
        return 0
    if args.dry_run or args.check:
        return _grid_checks(grid, select_cells(grid, args.only), dry_run=args.dry_run)
    if args.launcher == "local" and (args.resources or args.wait):
        raise ConfigError(f"{'--resources' if args.resources else '--wait'} is for the jobs of --launcher slurm|submitit; --launcher local runs the cells here")
    require_extra("plots", "adapt grid's Recall@K and loss plots")  # before hours of cells, not after
    require_writable(grid.report_dir, f"{grid.path}: report_dir")
    if not args.report_only:
        require_writable(grid.out_dir, f"{grid.path}: out_dir")
    command = shlex.join(["adapt", "grid", args.grid, *(["--start", start] if start else [])])
    if args.launcher != "local" and not args.report_only:
        return _grid_jobs(grid, args, command)
    outcomes = []
    if not args.report_only:
        try:
            outcomes = run_grid(grid, fit, only=args.only)
        except KeyboardInterrupt:
            write_reports(grid, command)  # what finished so far stays reported
            raise
    paths = write_reports(grid, command)
    print(f"reports in {grid.report_dir}/ ({len(paths)} files)")
    _warn_stale(grid, command)
    failed = [o.cell.id for o in outcomes if o.status == "failed"]
    if failed:
        print(f"{len(failed)} cell(s) failed (see error.json in their run dirs): {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def _warn_stale(grid, command: str) -> None:
    """Cells whose results belong to another config are left out of the reports: say so, or
    a table would silently lack them."""
    from adapt.commands.grid import cell_state

    stale = [c.id for c in grid.cells if cell_state(c) == "stale"]
    if stale:
        print(
            f"{len(stale)} cell(s) left out of the reports, their results are of another config than the grid's (`{command}` reruns them): {', '.join(stale)}",
            file=sys.stderr,
        )


def _grid_jobs(grid, args, command: str) -> int:
    """--launcher slurm|submitit: one job per pending cell; the last to finish writes the reports.
    Without --wait (slurm) it returns once they are queued; exit 1 if a cell failed."""
    from adapt.commands.grid.launchers import exit_status, launch

    rows = launch(grid, args.launcher, command, only=args.only, resources=args.resources or (), wait=args.wait)
    if args.launcher == "slurm" and not args.wait:
        print(f"watch them with: adapt grid {shlex.quote(args.grid)} --status; the last cell to finish writes the reports to {grid.report_dir}/ (or --report)")
        return 0
    failed = [s.cell.id for s in rows if s.state == "failed"]
    if failed:
        print(f"{len(failed)} cell(s) failed (adapt grid {shlex.quote(args.grid)} --status says why): {', '.join(failed)}", file=sys.stderr)
    return exit_status(rows)


def _grid_checks(grid, cells, dry_run: bool) -> int:
    """--dry-run: list the cells and flag those whose step plan cannot be made (cheap: reads
    the data, builds no model); --check: build every cell's model and first batches and run
    one forward pass. Exit 1 if any cell fails."""
    from adapt.commands.check import check_run, plan_check
    from adapt.commands.grid import check_cells, describe
    from adapt.errors import DataError

    if dry_run:
        print(describe(cells), end="")
        routes: dict = {}
        outcomes = check_cells(cells, lambda cfg: plan_check(cfg, routes), unchecked=(DataError,))
    else:
        outcomes = check_cells(cells, check_run, progress=True)
    failed = [o for o in outcomes if o.status == "failed"]
    unchecked = [o for o in outcomes if o.status == "unchecked"]
    verb = "listed" if dry_run else "checked"
    print(f"{len(cells)} of {len(grid.cells)} cells {verb}; runs in {grid.out_dir}/, reports in {grid.report_dir}/")
    if unchecked:
        print(f"{len(unchecked)} cell(s) not checked for feasibility (e.g. {unchecked[0].cell.id}: {unchecked[0].error})")
    for o in failed:
        print(f"{'infeasible' if dry_run else 'fails'}: {o.cell.id}: {o.error}", file=sys.stderr)
    if failed:
        print(f"{len(failed)} cell(s) would fail", file=sys.stderr)
    return 1 if failed else 0


def cmd_inspect(args) -> int:
    require_extra("viz", "adapt inspect")
    from adapt.inspect.record import inspect

    web_port = args.web_port if args.serve else None
    inspect(args.runs, args.queries, args.failures_only, args.top_k, args.out, web_port, args.traversal, args.opacity)
    return 0


def cmd_export(args) -> int:
    from adapt.commands.export import default_out, export_model
    from adapt.routes.adaptation import export_source

    source = export_source(args.source, args.root)
    out = Path(args.out) if args.out else default_out(source, args.format)
    # the export is made in a temp folder beside it, then renamed: check before converting
    require_writable(out.parent, "--out" if args.out else "--out (default RUN_DIR/export/FORMAT)")
    out, written = export_model(source, args.format, out, overwrite=args.overwrite)
    if not written:
        print(f"export in {out} is up to date")
        return 0
    from adapt.deploy.runtime import read_export

    meta = read_export(out)
    print(
        f"{meta['format']} export of {source.kind} {source.name} in {out}: {meta['descriptor']['dim']}-d descriptors, "
        f"fp32, min cosine {meta['check']['min_cosine_fp32']:.6f} to the torch model"
    )
    return 0


def _register_export(sub) -> None:
    from adapt.deploy.runtimes import RUNTIMES

    runtimes = RUNTIMES.values()
    extras = ", ".join(sorted({f"[{r.extra}]" for r in runtimes}))
    p = sub.add_parser("export", help=f"write a run's or a route's model as an inference model of {' or '.join(r.title for r in runtimes)} (needs {extras})")
    p.add_argument("source", metavar="RUN_OR_ROUTE", help="a run directory, or a route name under --root")
    p.add_argument("--format", required=True, choices=list(RUNTIMES), help=", ".join(f"{r.name} ({r.title})" for r in runtimes))
    p.add_argument("--out", default=None, metavar="DIR", help="export folder (default: RUN_DIR/export/FORMAT or ROOT/NAME/export/FORMAT)")
    p.add_argument("--root", default="routes", help="folder that holds the routes (default: routes)")
    p.add_argument("--overwrite", action="store_true", help="replace an export of other weights or settings at --out")
    p.set_defaults(func=cmd_export)


class IntermixedParser(argparse.ArgumentParser):
    """A parser whose commands take their flags anywhere among their positionals, as users
    of Hydra-style overrides type them (``adapt eval CONFIG a.b=c --overwrite d.e=f``).

    argparse's intermixed parsing refuses a parser with subcommands, so the command groups
    parse as usual and each leaf command (a parser without subcommands) parses intermixed;
    subparsers are made of this class too (argparse's default ``parser_class``)."""

    _intermixed = False

    def parse_known_args(self, args=None, namespace=None):
        if self._subparsers is not None or self._intermixed:
            return super().parse_known_args(args, namespace)
        # parse_known_intermixed_args calls back into parse_known_args: the flag routes those
        # inner calls to argparse's own parsing
        self._intermixed = True
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self._intermixed = False


def build_parser() -> argparse.ArgumentParser:
    parser = IntermixedParser(prog="adapt", description=__doc__, epilog=PRESETS_HELP)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"adapt {version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("eval", help="evaluate a model on a route (Recall@K)")
    _config_args(p)
    _overwrite_arg(p)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("train", help="train one regime (none|backbone|head|two_stage|joint), then evaluate")
    _config_args(p)
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    _overwrite_arg(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("pretrain", help="self-supervised pretraining of a ViT from scratch on a corpus, monitored and exported")
    _config_args(p)
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--report-only", action="store_true", help="only redraw the plots and README from the run dir's logs")
    _overwrite_arg(p)
    p.set_defaults(func=cmd_pretrain)

    p = sub.add_parser("config", help="configuration tools")
    csub = p.add_subparsers(dest="config_command", required=True)
    show = csub.add_parser("show", help="print the resolved config as YAML")
    _config_args(show)
    show.set_defaults(func=cmd_config_show)

    p = sub.add_parser("data", help="dataset tools")
    dsub = p.add_subparsers(dest="data_command", required=True)
    show = dsub.add_parser("show", help="what the reader read: frames, order, steps, split blocks, ground-truth coverage")
    _config_args(show)
    show.set_defaults(func=cmd_data_show)

    p = sub.add_parser("synth", help="render the procedural route world, or ('corpus') the pretraining corpus")
    p.add_argument(
        "what",
        nargs="?",
        choices=["world", "corpus"],
        default="world",
        help="world: one seed's traversals (the demo's target is seed 0); corpus: one drawn world per seed >= 1000",
    )
    p.add_argument("--out", required=True, help="output folder (generic traversal format)")
    p.add_argument("--seed", type=int, default=0, help="world seed (world only)")
    p.add_argument("--seeds", default=None, help="corpus seeds, e.g. 1000-1199 or 1000,1005-1010 (corpus only; default 1000-1199)")
    p.add_argument("--frames", type=int, default=None, help="frames per traversal (default: world 300, corpus 120)")
    p.add_argument("--traversals", default=SYNTH_TRAVERSALS, help="comma-separated presets (world only)")
    p.add_argument(
        "--size",
        type=int,
        default=None,
        help="square frame size in pixels (default 224, as the demo's world: a corpus rendered smaller differs from its downsampled frames)",
    )
    p.add_argument("--montage", default="", help="also write a montage PNG (world: the same places; corpus: one frame per traversal)")
    p.add_argument("--overwrite", action="store_true", help="world only: replace the world adapt synth wrote in a non-empty --out (its other files stay)")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("report", help="Recall@K table (markdown + CSV) from run directories")
    p.add_argument("runs", nargs="+", help="run directories with metrics.json")
    p.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="writes PATH.md and PATH.csv; a .md or .csv suffix is dropped first, any other stays in the name (table.v2: table.v2.md)",
    )
    p.add_argument("--title", default=None, help="table title (default: how many runs, their regimes and blocks)")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("grid", help="run an ablation grid (configs/grids/*.yaml), then write its reports")
    p.add_argument("grid", help="grid YAML, or a shipped grid's name, e.g. demo")
    p.add_argument("--only", default=None, metavar="PATTERNS", help="comma-separated globs on cell ids")
    p.add_argument("--dry-run", action="store_true", help="list the cells and their overrides, flag cells whose step plan is infeasible; run nothing")
    p.add_argument("--check", action="store_true", help="build every cell's model, data plan and first batch, run one forward pass; train nothing")
    p.add_argument("--show", metavar="CELL", default=None, help="print a cell's resolved config (YAML) and where its values came from")
    p.add_argument("--set", action="extend", nargs="+", metavar="A.B=C", help="overrides for every cell, after its own (not name/out_dir)")
    p.add_argument(
        "--start",
        choices=("auto", "dino", "generic"),
        default=None,
        help="the backbone every cell starts from, in place of the grid's generic ViT-S/16: dino (DINO ViT-S/16 from the hub), generic (the ViT-S/16 made here) or auto (dino where this machine can get it; what make demo uses)",
    )
    p.add_argument("--report", "--report-only", dest="report_only", action="store_true", help="only (re)write the reports from the cells finished so far")
    p.add_argument(
        "--launcher",
        choices=("local", "submitit", "slurm"),
        default="local",
        help="local: run the cells here, one after another (default); slurm: submit each pending cell as a SLURM job (needs [cluster]); submitit: the same jobs as processes on this machine",
    )
    p.add_argument(
        "--resources",
        action="extend",
        nargs="+",
        metavar="KEY=VALUE",
        help="job resources for every cell, over the grid file's: partition, nodes, tasks_per_node, gpus_per_task, cpus_per_task, mem, time, account, qos, sbatch.FLAG, setup",
    )
    p.add_argument("--wait", action="store_true", help="--launcher slurm: watch the jobs until every cell has finished (submitit always waits)")
    p.add_argument(
        "--status", action="store_true", help="print each cell's state: pending, queued, running, requeued, done or failed (with its log's last line)"
    )
    p.set_defaults(func=cmd_grid)

    p = sub.add_parser("inspect", help="rerun recording of a run's retrievals and failures (two runs: where they disagree)")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="an evaluated run directory, or two to compare")
    p.add_argument("--failures-only", action="store_true", help="only queries whose top-1 is wrong")
    p.add_argument("--queries", default=None, metavar="IDS", help="query frame ids, e.g. 3,17,40-60")
    p.add_argument("--top-k", type=int, default=5, help="retrievals shown per query")
    p.add_argument("--traversal", default=None, help="query traversal shown (default: the run's first)")
    p.add_argument("--out", default=None, metavar="FILE.rrd", help="recording path (default: RUN_DIR/inspect.rrd)")
    p.add_argument("--opacity", type=float, default=0.45, help="starting opacity of the cluster overlay, 0..1 (the viewer can change it)")
    p.add_argument("--serve", action="store_true", help="then serve it in the web viewer on localhost (Ctrl-C stops)")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port for --serve")
    p.set_defaults(func=cmd_inspect)

    from adapt.routes.cli import register as register_route_commands

    register_route_commands(sub)
    _register_export(sub)
    return parser


def one_line(message: str) -> str:
    """A message on one line: a reason quoted from a library may span several."""
    return "; ".join(line.strip() for line in message.splitlines() if line.strip()) or "unknown error"


def _fail(message: str) -> None:
    """The error on a line of its own: a progress bar that the error cut short would otherwise
    keep the line, and the message would trail after it. Under torchrun rank 0 says it once."""
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()
    notice(message, sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    # the command as a user would retype it, recorded in run metadata and table headers
    args.command_line = ["adapt", *argv]
    logging.basicConfig(
        # under torchrun the other ranks log nothing below an error: rank 0 says it once
        level=(logging.DEBUG if args.verbose else logging.INFO) if is_main_process() else logging.ERROR,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    # faiss logs every SIMD variant it tries to load at INFO
    logging.getLogger("faiss").setLevel(logging.WARNING)
    from adapt.utils.device import keep_freed_memory

    keep_freed_memory()
    try:
        return args.func(args)
    except AdaptError as e:
        _fail(f"adapt: error: {one_line(str(e))}")
        return 2
    except OSError as e:
        # a full disk, or a folder it may not write, outside an atomic write (a frame, a log
        # line, a lock file) is the user's to fix too
        if out_of_space(e):
            _fail(f"adapt: error: {no_space_message(e.filename or '?')}")
        elif e.errno in UNWRITABLE and e.filename:
            _fail(f"adapt: error: {unwritable_message(e.filename, e)}")
        else:
            raise
        return 2
    except KeyboardInterrupt:
        _fail("adapt: interrupted")
        return 130
