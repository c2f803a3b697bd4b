"""Readers of on-disk route datasets, each returning a ``Route``: ``generic`` (the traversal
folders that ``adapt synth`` and route ingestion write), ``gardens_point``, ``vprbench``, ``utm``,
``robotcar`` and ``route`` (an ingested robot route, with its per-pair ground truth), with
``common`` holding what they share; ``FORMATS`` maps each ``data.format`` name to its reader. Every
reader takes ``(root, match, window, radius_m)``: the dataset folder and the correspondence
settings of ``data.*``; ``adapt.commands.build.build_route`` is the only caller that reads the
config. Part of ``adapt.data`` (layer 1): may import that layer (``adapt.data``, ``adapt.augment``,
``adapt.synth``), ``adapt.utils`` and ``adapt.errors``."""

from adapt.data.formats import gardens_point, generic, robotcar, route, utm, vprbench

FORMATS = {
    "generic": generic.load,
    "gardens_point": gardens_point.load,
    "vprbench": vprbench.load,
    "utm": utm.load,
    "robotcar": robotcar.load,
    "route": route.load,
}
