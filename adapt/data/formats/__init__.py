"""Readers of on-disk route datasets, each returning a ``Route``.

Every reader takes ``(root, match, window, radius_m)``: the dataset folder and the
correspondence settings of ``data.*``. ``adapt.recipes.build.build_route`` is the only caller that
reads the config.
"""

from adapt.data.formats import gardens_point, generic, robotcar, route, utm, vprbench


FORMATS = {
    "generic": generic.load,
    "gardens_point": gardens_point.load,
    "vprbench": vprbench.load,
    "utm": utm.load,
    "robotcar": robotcar.load,
    "route": route.load,
}
