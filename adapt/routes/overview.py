"""``adapt route models`` and ``adapt route show``: a route at a glance, read only.

``models_table`` lists the versions (created, parent, traversals seen, steps, R@1 per
condition where measured, the active one marked); ``show`` adds the traversals (frames,
order ingested, condition), the active version's maps with their calibrated thresholds, and
the last evaluation (the newest version's gate).
"""

from __future__ import annotations

from tabulate import tabulate

from adapt.routes import versions
from adapt.routes.mapping import map_names
from adapt.utils.io import read_json_object_or_empty


def _r1(metrics: dict) -> str:
    return ", ".join(f"{c} {v:.3f}" for c, v in metrics.items()) or "-"


def models_table(store) -> str:
    store.require()
    active = versions.active_name(store)
    rows = []
    for name in versions.names(store):
        info = versions.get(store, name).info()
        seen = ", ".join(info.get("traversals") or {}) or ("(off the shelf)" if name == versions.BASE else "-")
        rows.append(
            [
                ("* " if name == active else "  ") + name,
                str(info.get("created", ""))[:19],
                info.get("parent") or "-",
                seen,
                info.get("steps", 0),
                _r1(info.get("metrics") or {}),
            ]
        )
    if not rows:
        return f"route '{store.name}' has no model versions yet; run `adapt route adapt {store.name}`"
    table = tabulate(rows, headers=["version", "created", "parent", "traversals", "steps", "R@1"], tablefmt="simple", disable_numparse=True)
    return table + "\n(* active)"


def _maps(store, active: str | None) -> list[str]:
    lines = []
    for t in map_names(store, None if active is None else active):
        info = read_json_object_or_empty(versions.get(store, active).maps_dir / t / "map.json")
        cal = info.get("calibration") or {}
        if cal.get("calibrated"):
            shown = ", ".join(
                f"{mode} {p['threshold']:.3f}" if isinstance(p, dict) else f"{mode} none reaches it"
                for mode, p in cal.items()
                if mode not in ("calibrated", "target_precision", "queries", "frames")
            )
            lines.append(f"  {t}: {info.get('frames', '?')} frames; thresholds at precision {cal['target_precision']:g}: {shown}")
        else:
            lines.append(f"  {t}: {info.get('frames', '?')} frames; no calibrated threshold ({cal.get('why', 'not calibrated')})")
    return lines or ["  none; build one with `adapt route map " + store.name + " --traversal T`"]


def _last_evaluation(store) -> list[str]:
    adapted = [n for n in versions.names(store) if n != versions.BASE]
    if not adapted:
        return ["  none yet"]
    info = versions.get(store, adapted[-1]).info()
    verdict = info.get("gate")
    if not verdict:
        return [f"  {adapted[-1]}: {info.get('evaluation', 'no gate recorded')}"]
    lines = [f"  {adapted[-1]} against {info.get('gated_against')}: {'passed' if verdict['passed'] else 'refused'} (margin {verdict['margin']:g} R@1)"]
    for c, r in verdict["conditions"].items():
        if r["delta"] is None:
            continue
        ci = f" [{r['ci'][0]:+.3f}, {r['ci'][1]:+.3f}]" if r.get("ci") else ""
        lines.append(f"    {c}: {r['parent']:.3f} -> {r['new']:.3f} ({r['delta']:+.3f}{ci}, {r['queries']} queries)")
    return lines


def show(store) -> str:
    store.require()
    active = versions.active_name(store)
    out = [f"route '{store.name}' ({store.dir})", "traversals (in the order ingested; the first is the database):"]
    for i, t in enumerate(store.traversal_names(), start=1):
        meta = store.meta(t)
        extra = (", positions" if meta.get("positions") else "") + (f", condition {meta['condition']}" if meta.get("condition") else "")
        out.append(f"  {i}. {t}: {meta.get('frames', '?')} frames{extra}")
    out.append("versions:")
    out += ["  " + line for line in models_table(store).splitlines()]
    out.append(f"active: {active or 'none'}")
    out.append(f"maps of {active or 'the route'}:")
    out += _maps(store, active)
    out.append("last evaluation:")
    out += _last_evaluation(store)
    return "\n".join(out)
