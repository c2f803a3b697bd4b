"""Photos, the patch maps over them, heat maps with their colour bars, and legends."""

from __future__ import annotations

import colorsys
import math

import numpy as np
import rerun as rr
from matplotlib import colormaps

from adapt.visualization.rerun_views.style import GREEN, GREY, HEAT, INK, RED

# a legend's cell: a unit swatch and, under it, the room its label is drawn in
LEGEND_PITCH = (1.6, 1.8)


def cluster_colour(k: int) -> tuple[int, int, int]:
    # golden-ratio hue steps: neighbouring cluster ids get far-apart colours, for any m
    r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def log_legend(rec, entity: str, labels: list[str], cols: int, colours=None, class_ids=None) -> None:
    """Filled swatches in a grid of ``cols`` columns, each label under its own swatch: a box's
    own label is wrapped to the box's width and drawn over the next row, so the labels are
    points of their own, one cell apart. Colours come from ``colours`` or, by ``class_ids``,
    from the annotation context."""
    n = len(labels)
    ids = np.arange(n)
    dx, dy = LEGEND_PITCH
    centres = np.stack([ids % cols * dx + 0.5, ids // cols * dy + 0.5], 1)
    # an outline as wide as the box is a filled square (boxes have no fill); a class id would
    # also draw its class name over the swatch, in the swatch's own colour (unreadable on the
    # light ones, and into the neighbours): the label under each swatch names it instead
    swatches = rr.Boxes2D(centers=centres, half_sizes=np.full((n, 2), 0.25), radii=0.25, colors=colours, class_ids=class_ids, show_labels=False)
    rec.log(f"{entity}/swatches", swatches, static=True)
    names = rr.Points2D(centres + [0.0, 0.5], radii=-0.1, colors=[INK], labels=labels, show_labels=True)
    rec.log(f"{entity}/labels", names, static=True)


def log_annotations(rec, clusters: int) -> None:
    """One class map at the root, so a cluster has the same colour and name in every image,
    and a legend: one swatch per cluster, numbered (the view's title says what the numbers are)."""
    rec.log("/", rr.AnnotationContext([(k, f"cluster {k}", cluster_colour(k)) for k in range(clusters)]), static=True)
    log_legend(rec, "legend/clusters", [str(k) for k in range(clusters)], math.ceil(math.sqrt(clusters)), class_ids=np.arange(clusters))


def log_photo(
    rec, entity: str, image: np.ndarray, label: str | None = None, correct: bool | None = None, crop: tuple[int, int, int, int] | None = None
) -> None:
    """The photo at its own aspect ratio; ``crop`` = (left, top, width, height) of the
    network's input inside it, outlined when it is not the whole photo."""
    rec.log(f"{entity}/image", rr.Image(image).compress(jpeg_quality=90))
    h, w = image.shape[:2]
    if crop is not None and tuple(crop) != (0, 0, w, h):
        left, top, cw, ch = crop
        rec.log(f"{entity}/image/network_input", rr.Boxes2D(mins=[[left, top]], sizes=[[cw, ch]], colors=[(255, 255, 255, 140)], radii=-1.0, draw_order=2.0))
    if label is not None:
        colour = GREY if correct is None else GREEN if correct else RED
        border = rr.Boxes2D(mins=[[0, 0]], sizes=[[w, h]], colors=[colour], radii=-3.0, labels=[label], show_labels=True)
        rec.log(f"{entity}/image/border", border)


def log_missing_photo(rec, entity: str, size: tuple[int, int], label: str) -> None:
    """A grey frame saying why a photo panel has no photo at this query: an entity without
    data here would show the last query's photo, or none at all ("No data available")."""
    log_photo(rec, entity, np.full((*size, 3), 235, dtype=np.uint8), label)


def log_patch_maps(
    rec, entity: str, patch: int, offset: tuple[int, int], value_range: tuple[float, float], assign=None, dustbin=None, attention=None, opacity: float = 0.45
) -> None:
    """SALAD family: arg-max cluster over the photo (scaled from patch grid to pixels and moved
    to the network's crop), its own layer so the viewer can change its opacity, and the
    dustbin mass (0..1 of a patch); other heads: CLS attention. Heat maps keep their values
    (the viewer shows them on hover), coloured on one ``value_range`` for every query."""
    if assign is not None:
        place = rr.Transform3D(translation=[offset[0], offset[1], 0], scale=[patch, patch, 1])
        rec.log(f"{entity}/image/assignment", place, rr.SegmentationImage(assign.astype(np.uint16), opacity=opacity, draw_order=1.0))
    for kind, values in (("dustbin", dustbin), ("attention", attention)):
        if values is not None:
            rec.log(
                f"{entity}/{kind}", rr.DepthImage(values.astype(np.float32), meter=1.0, colormap=HEAT, depth_range=value_range, magnification_filter="nearest")
            )


def log_colour_bar(rec, entity: str, lo: float, hi: float, grid: tuple[int, int], unit: float = 1.0) -> None:
    """A bar under a heat map of ``grid`` (h, w) cells that says which value each colour is,
    its two ends labelled (the view's title names the quantity: a name between the ends ran
    into them under a small map); ``unit`` sizes it, in cells (1 under a patch grid, more
    under a large matrix)."""
    h, w = grid
    steps = 64
    bar = np.linspace(lo, hi, steps, dtype=np.float32)[None, :]
    rec.log(
        f"{entity}/colorbar",
        rr.Transform3D(translation=[0, h + 0.2 * unit, 0], scale=[w / steps, 0.35 * unit, 1]),
        rr.DepthImage(bar, meter=1.0, colormap=HEAT, depth_range=[lo, hi]),
        static=True,
    )
    y = h + 0.85 * unit
    ends = rr.Points2D([[0, y], [w, y]], radii=-0.1, colors=[INK], labels=[f"{lo:.3g}", f"{hi:.3g}"], show_labels=True)
    rec.log(f"{entity}/colorbar_labels", ends, static=True)
    # unseen corners below and beside the labels: a view fits its bounds to the data, not to the
    # text drawn under a point, and cut the labels off where the view is short
    room = rr.Points2D([[-0.15 * w, y + 0.9 * unit], [1.15 * w, y + 0.9 * unit]], radii=-0.1, colors=[(0, 0, 0, 0)])
    rec.log(f"{entity}/colorbar_room", room, static=True)


def heat_rgb(values: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(H, W, 3) uint8 of ``values`` on the heat colormap stretched to their range, and that
    range (what a colour bar beside them says)."""
    lo, hi = float(values.min()), float(values.max())
    rgb = colormaps[HEAT](np.clip((values - lo) / max(hi - lo, 1e-12), 0, 1))[..., :3]
    return (rgb * 255).astype(np.uint8), lo, hi
