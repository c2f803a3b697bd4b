"""Adapt to a robot's recorded route: ``adapt route ingest | adapt | map | localize | eval |
models | show | use | prune``.

Module map: ``sources`` (videos, frame folders, MCAP and ROS 1 bags), ``sampling`` (positions at
image times, which frames to keep), ``ingest`` (recording -> traversal), ``store`` (the on-disk
layout under ``routes/NAME/``), ``versions`` (model versions, the active one, the layout before
versions), ``adaptation`` (the route's config, continuing from the active version, loading a
version's model), ``growth`` (one adaptation through ``adapt.commands.fit`` to a new, gated
version), ``gate`` (the new version against the one it would replace, per condition),
``manage`` (``route use``, ``route prune``), ``overview`` (``route models``, ``route show``),
``mapping`` (FAISS maps of a version, tied to its checkpoint),
``localize_files`` (``adapt route localize``: the image files, folders, videos and bags it is
given, through one Localizer), ``localizer`` (``adapt.Localizer``: a route's model and map loaded
once, then any number of queries), ``backends`` (what runs its network, on how many threads),
``compare`` (Recall@K before/after), ``recording`` (rerun view of localisations), ``cli``. The
route as an ``adapt.data`` Route is ``adapt.data.formats.route``; ``adapt.load`` is
``adapt.commands.loading``. Layer 6, the application on top of the commands: may import
``adapt.commands``, ``adapt.inspect``, ``adapt.config`` and every layer below; only ``adapt.cli``
(and the root's ``adapt.Localizer``) import it."""
