"""Readers of on-disk route datasets, each returning a ``Route``.

Every reader takes ``(root, match, window, radius_m)``: the dataset folder and the
correspondence settings of ``data.*``. ``adapt.build.build_route`` is the only caller that
reads the config.
"""

from adapt.data.formats import gardens_point, generic, robotcar, utm, vprbench



def _route(root, match, window, radius_m):
    """A route ingested by ``adapt route ingest`` (imported late: it builds on ``generic``)."""
    from adapt.routes.dataset import load

    return load(root, match=match, window=window, radius_m=radius_m)


FORMATS = {
    "generic": generic.load,
    "gardens_point": gardens_point.load,
    "vprbench": vprbench.load,
    "utm": utm.load,
    "robotcar": robotcar.load,
    "route": _route,
}
