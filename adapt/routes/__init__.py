"""Adapt to a robot's recorded route: ``adapt route ingest | adapt | map | localize | eval``.

Module map: ``sources`` (videos, frame folders, MCAP and ROS 1 bags), ``sampling`` (positions at
image times, which frames to keep), ``ingest`` (recording -> traversal), ``store`` (the on-disk
layout under ``routes/NAME/``), ``adaptation`` (joint adaptation through ``adapt.recipes.fit``, the
route's config, loading its adapted model), ``mapping`` (FAISS maps tied to a checkpoint),
``localize`` and ``localizer`` (``adapt.Localizer``), ``backends`` (what runs its network, on how
many threads), ``compare`` (Recall@K before/after),
``recording`` (rerun view of localisations), ``cli``. The route as an ``adapt.data`` Route is
``adapt.data.formats.route``; ``adapt.load`` is ``adapt.recipes.loading``. Layer 6, the application
on top of the recipes: may import ``adapt.recipes``, ``adapt.config`` and every layer below; only
``adapt.cli`` (and the root's ``adapt.Localizer``) import it."""
