"""Recipes: the entry points that turn a config into work, the first layer above the config.
``build`` is the one place that maps a ``Config`` to constructor arguments (``training_run``
assembles everything ``fit``, ``pretrain`` and ``check`` train in one call); ``fit`` (``adapt train``), ``eval`` (``adapt eval``),
``pretrain`` (``adapt pretrain``), ``check`` (will this config train?), ``export``
(``adapt export``), ``runs`` (run directories and what they record), ``loading``
(``adapt.load``) and ``start`` (whether the demo and the study start from DINO ViT-S/16 or the
ViT-S/16 made here); ``grid/`` runs ablation grids, ``reports/`` writes their tables and figures,
``inspect/`` is ``adapt inspect``. Layer 5: may import ``adapt.config`` and every layer below;
``adapt.routes`` and ``adapt.cli`` sit above and import it."""
