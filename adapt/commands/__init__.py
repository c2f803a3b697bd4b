"""Commands: the entry points that turn a config into work (``adapt train``, ``eval``,
``pretrain``, ``export``, ``grid``), the first layer above the config. ``build`` is the one
place that maps a ``Config`` to constructor arguments (``training_run`` assembles everything
``fit``, ``pretrain`` and ``check`` train in one call); ``fit`` (``adapt train``), ``eval``
(``adapt eval``), ``pretrain`` (``adapt pretrain``), ``check`` (will this config train?),
``export`` (``adapt export``), ``runs`` (run directories and what they record), ``loading``
(``adapt.load``) and ``start`` (whether the demo and the study start from DINO ViT-S/16 or the
ViT-S/16 made here); ``grid/`` runs ablation grids. Layer 5, beside ``adapt.reports`` (the
tables and figures of finished runs) and ``adapt.inspect`` (``adapt inspect``): may import
those, ``adapt.config`` and every layer below; ``adapt.routes`` and ``adapt.cli`` sit above and
import it."""
