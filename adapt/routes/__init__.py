"""Adapt to a robot's recorded route: ``adapt route ingest | adapt | map | localize | eval``.

Module map: ``sources`` (videos, frame folders, MCAP and ROS 1 bags), ``sampling`` (positions
at image times, which frames to keep), ``ingest`` (recording -> traversal), ``store`` (the
on-disk layout under ``routes/NAME/``), ``dataset`` (the route as an ``adapt.data`` Route),
``adaptation`` (joint adaptation through ``adapt.recipes.fit``), ``model`` (loading the
adapted model), ``mapping`` (FAISS maps tied to a checkpoint), ``localize``, ``evaluate``
(Recall@K before/after), ``recording`` (rerun view of localisations), ``cli``.
"""
