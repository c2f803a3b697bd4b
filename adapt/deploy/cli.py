"""``adapt export``: only argparse is imported here; the command imports what it runs."""

from __future__ import annotations

from pathlib import Path


def cmd_export(args) -> int:
    from adapt.deploy.export import export_model, load_source

    source = load_source(args.source, args.root)
    out, written = export_model(source, args.format, args.out and Path(args.out), overwrite=args.overwrite)
    if not written:
        print(f"export in {out} is up to date")
        return 0
    from adapt.deploy.runtime import read_export

    meta = read_export(out)
    print(f"{meta['format']} export of {source.kind} {source.name} in {out}: {meta['descriptor']['dim']}-d descriptors, "
          f"fp32, min cosine {meta['check']['min_cosine_fp32']:.6f} to the torch model")
    return 0


def register(sub) -> None:
    """Add ``export`` to the ``adapt`` subparsers ``sub``."""
    p = sub.add_parser("export", help="write a run's or a route's model as an OpenVINO or ONNX inference model (needs [deploy])")
    p.add_argument("source", metavar="RUN_OR_ROUTE", help="a run directory, or a route name under --root")
    p.add_argument("--format", required=True, choices=["openvino", "onnx"], help="openvino (OpenVINO IR) or onnx")
    p.add_argument("--out", default=None, metavar="DIR", help="export folder (default: RUN_DIR/export/FORMAT or ROOT/NAME/export/FORMAT)")
    p.add_argument("--root", default="routes", help="folder that holds the routes (default: routes)")
    p.add_argument("--overwrite", action="store_true", help="replace an export of other weights or settings at --out")
    p.set_defaults(func=cmd_export)
