"""``adapt route ...``: from a robot's recordings to localisation on its route.

    adapt route ingest SOURCE... --route NAME [--topic T] [--fps F | --every-metres D]
    adapt route adapt NAME [CONFIG] [overrides] [--from-start] [--promote] [--resume]
    adapt route map NAME --traversal T [--version V]
    adapt route localize NAME QUERY... [--map T] [--version V] [--top-k K] [--model EXPORT_DIR] [--threads N] [--json FILE] [--rerun FILE.rrd]
    adapt route eval NAME --query T1 --database T2 [--version V]
    adapt route models NAME | show NAME | use NAME VERSION | prune NAME --keep N

Only argparse is imported here; each command imports what it runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from adapt.utils.extras import require_extra
from adapt.utils.io import atomic_write_text, require_writable_file


def _store(args):
    from adapt.routes.store import RouteStore

    return RouteStore(Path(args.root), args.name)


def _require_outputs(args, *options: str) -> None:
    """The files ``options`` (--json, --rerun) name, checked writable before the model and map
    are read: they are written last."""
    for option in options:
        if path := getattr(args, option.lstrip("-")):
            require_writable_file(path, option)


def _write_json(path: str, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2) + "\n")
    print(f"JSON in {path}")


def _sampling(args):
    from adapt.routes.sampling import Sampling

    return Sampling(fps=args.fps, every_metres=args.every_metres)


def cmd_ingest(args) -> int:
    from adapt.routes.ingest import ingest
    from adapt.routes.store import RouteStore

    store = RouteStore(Path(args.root), args.route)
    done = ingest(store, [Path(s) for s in args.sources], topic=args.topic, pose_topic=args.pose_topic, sampling=_sampling(args), name=args.name)
    for (name, new), src in zip(done, args.sources):
        meta = store.meta(name)
        state = f"{meta['frames']} frames" + (", positions" if meta.get("positions") else "") if new else "unchanged (already ingested)"
        print(f"{src} -> {store.traversals_dir / name}: {state}")
    return 0


def cmd_adapt(args) -> int:
    from adapt.routes.adaptation import adapt_route

    config, overrides = args.config, list(args.overrides)
    # ``adapt route adapt NAME a.b=c`` without a file: the first positional is then an override
    if config and "=" in config and not Path(config).exists():
        config, overrides = None, [config, *overrides]
    done = adapt_route(_store(args), config, overrides, args.command_line, from_start=args.from_start, promote=args.promote, resume=args.resume)
    if not done.trained:
        print(f"{done.version} in {done.dir} is up to date (active: {done.active})")
    else:
        print(f"adapted {done.version} in {done.dir}; active: {done.active}")
    return 0


def cmd_models(args) -> int:
    from adapt.routes.overview import models_table

    print(models_table(_store(args)))
    return 0


def cmd_show(args) -> int:
    from adapt.routes.overview import show

    print(show(_store(args)))
    return 0


def cmd_use(args) -> int:
    from adapt.routes.manage import use_version

    use_version(_store(args), args.version)
    print(f"active: {args.version}")
    return 0


def cmd_prune(args) -> int:
    from adapt.routes.manage import prune

    removed, held = prune(_store(args), args.keep)
    print(f"removed {', '.join(removed)} with their maps" if removed else "no version to remove")
    if held:
        print(f"kept {', '.join(held)}: held by a running localiser")
    return 0


def cmd_map(args) -> int:
    from adapt.routes.mapping import build_map

    folder, built = build_map(_store(args), args.traversal, args.version)
    print(f"map in {folder}" if built else f"map in {folder} is up to date")
    return 0


def cmd_localize(args) -> int:
    from adapt.routes.localize_files import format_table, localize

    if args.rerun:
        require_extra("viz", "adapt route localize --rerun")
    _require_outputs(args, "--json", "--rerun")
    result = localize(
        _store(args),
        [Path(q) for q in args.queries],
        map_traversal=args.map,
        k=args.top_k,
        topic=args.topic,
        pose_topic=args.pose_topic,
        sampling=_sampling(args),
        rerun=args.rerun and Path(args.rerun),
        export=args.model and Path(args.model),
        single_frame=args.single_frame,
        threads=args.threads,
        version=args.version,
    )
    print(format_table(result))
    m = result["matching"]
    print(
        f"matching: {m['method']}" + (f" along the route (L {m['length']}; --single-frame matches each frame alone)" if m["method"] != "single-frame" else "")
    )
    if result["unreadable"]:
        print(f"{len(result['unreadable'])} unreadable query image(s) left out, first: {result['unreadable'][0]}")
    if args.json:
        _write_json(args.json, result)
    if args.rerun:
        print(f"recording in {args.rerun}")
    return 0


def cmd_eval(args) -> int:
    from adapt.routes.compare import evaluate_route, format_table

    _require_outputs(args, "--json")
    result = evaluate_route(_store(args), args.query, args.database, args.split, args.version)
    print(format_table(result))
    if args.json:
        _write_json(args.json, result)
    return 0


def _sampling_args(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--topic", help="image topic of a bag (default: its only sensor_msgs/Image or CompressedImage topic)")
    p.add_argument("--pose-topic", help="NavSatFix or Odometry topic of a bag (default: its only NavSatFix, else its only Odometry)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fps", type=float, help=f"keep {what} at this rate (default: every frame)")
    g.add_argument("--every-metres", type=float, metavar="D", help=f"keep {what} every D metres travelled (needs positions)")


def register(sub) -> None:
    """Add the ``route`` command group to the ``adapt`` subparsers ``sub``."""
    root = argparse.ArgumentParser(add_help=False)
    root.add_argument("--root", default="routes", help="folder that holds the routes (default: routes)")
    p = sub.add_parser("route", help="adapt to a robot's recorded route: ingest, adapt, map, localize, eval, models, show, use, prune")
    rsub = p.add_subparsers(dest="route_command", required=True)

    q = rsub.add_parser("ingest", parents=[root], help="add recordings (videos, frame folders, MCAP or ROS 1 bags) as traversals")
    q.add_argument("sources", nargs="+", metavar="SOURCE", help="video file, folder of frames, .mcap (or rosbag2 folder) or .bag")
    q.add_argument("--route", required=True, help="route name (a folder under --root)")
    q.add_argument("--name", help="traversal name (default: the source's file name)")
    _sampling_args(q, "frames")
    q.set_defaults(func=cmd_ingest)

    q = rsub.add_parser("adapt", parents=[root], help="joint in-context adaptation on all the route's traversals (no labels)")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("config", nargs="?", help="YAML config (overrides of the defaults)")
    q.add_argument("overrides", nargs="*", help="dotted overrides, e.g. train.epochs=5")
    q.add_argument("--from-start", action="store_true", help="train every traversal from the start weights (default: continue from the active version)")
    q.add_argument("--promote", action="store_true", help="make the new version active even where the gate finds it worse")
    q.add_argument("--resume", action="store_true", help="finish the interrupted adaptation of the route")
    q.set_defaults(func=cmd_adapt)

    q = rsub.add_parser("map", parents=[root], help="index a traversal's descriptors for localisation")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("--traversal", required=True, help="traversal to map")
    q.add_argument("--version", help="model version to map with (default: the active one)")
    q.set_defaults(func=cmd_map)

    q = rsub.add_parser("localize", parents=[root], help="top-K map frames for query images, a folder, a video or a bag")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("queries", nargs="+", metavar="QUERY", help="image file, folder of frames, video or bag")
    q.add_argument("--map", help="mapped traversal to search (default: the route's only map)")
    q.add_argument("--version", help="model version (default: the active one)")
    q.add_argument("-k", "--top-k", type=int, default=5, help="matches per query (default: 5)")
    q.add_argument("--json", metavar="FILE", help="also write the matches as JSON")
    q.add_argument("--rerun", metavar="FILE.rrd", help="also write a rerun recording: each query beside its matches")
    q.add_argument(
        "--model", metavar="EXPORT_DIR", help="run the network from an `adapt export` folder (OpenVINO or ONNX; needs [deploy]) instead of the route's model.pt"
    )
    q.add_argument("--single-frame", action="store_true", help="match every frame alone (default: a recording's frames along the route, eval.sequence)")
    q.add_argument(
        "--threads",
        type=int,
        metavar="N",
        help="torch (and an export's runtime) threads (default: the route's runtime.localize_threads, 1: "
        "what a CPU shared with other processes runs one image fastest on)",
    )
    _sampling_args(q, "query frames")
    q.set_defaults(func=cmd_localize)

    q = rsub.add_parser("eval", parents=[root], help="Recall@K before and after adaptation")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("--query", required=True, help="query traversal")
    q.add_argument("--database", required=True, help="database traversal")
    q.add_argument("--split", choices=("test", "val", "train", "all"), help="temporal block evaluated (default: the config's eval.split)")
    q.add_argument("--version", help="model version evaluated against the off-the-shelf start (default: the active one)")
    q.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    q.set_defaults(func=cmd_eval)

    q = rsub.add_parser("models", parents=[root], help="the route's model versions, their lineage and R@1")
    q.add_argument("name", metavar="NAME", help="route name")
    q.set_defaults(func=cmd_models)

    q = rsub.add_parser("show", parents=[root], help="the route at a glance: traversals, versions, maps, last evaluation")
    q.add_argument("name", metavar="NAME", help="route name")
    q.set_defaults(func=cmd_show)

    q = rsub.add_parser("use", parents=[root], help="make a model version active (building the maps it lacks)")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("version", metavar="VERSION", help="e.g. v002 (see `adapt route models`)")
    q.set_defaults(func=cmd_use)

    q = rsub.add_parser("prune", parents=[root], help="remove old model versions with their maps")
    q.add_argument("name", metavar="NAME", help="route name")
    q.add_argument("--keep", type=int, required=True, metavar="N", help="adapted versions to keep, newest first (the active one always stays)")
    q.set_defaults(func=cmd_prune)
