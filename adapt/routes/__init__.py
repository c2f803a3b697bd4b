"""Adapt to a robot's recorded route: ``adapt route ingest | adapt | map | localize | eval``.

Module map: ``sources`` (videos, frame folders, MCAP and ROS 1 bags), ``sampling`` (positions at
image times, which frames to keep), ``ingest`` (recording -> traversal), ``store`` (the on-disk
layout under ``routes/NAME/``), ``adaptation`` (joint adaptation through ``adapt.commands.fit``, the
route's config, loading its adapted model), ``mapping`` (FAISS maps tied to a checkpoint),
``localize_files`` (``adapt route localize``: the image files, folders, videos and bags it is
given, through one Localizer), ``localizer`` (``adapt.Localizer``: a route's model and map loaded
once, then any number of queries), ``backends`` (what runs its network, on how many threads),
``compare`` (Recall@K before/after), ``recording`` (rerun view of localisations), ``cli``. The
route as an ``adapt.data`` Route is ``adapt.data.formats.route``; ``adapt.load`` is
``adapt.commands.loading``. Layer 6, the application on top of the commands: may import
``adapt.commands``, ``adapt.inspect``, ``adapt.config`` and every layer below; only ``adapt.cli``
(and the root's ``adapt.Localizer``) import it."""
