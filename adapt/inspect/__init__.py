"""``adapt inspect``: ``collect`` gathers what a view needs from a finished run (its saved
per-query results, the queries to show, and the descriptors and patch maps recomputed for them),
``record`` decides what each view shows and writes the rerun recording through
``adapt.visualization.rerun_views``, ``describe`` writes its labels and documents, and
``along_route`` replays matching along the route for the views of it (``adapt route localize
--rerun`` draws those too). Layer 5, beside ``adapt.commands`` and
``adapt.reports``: may import ``adapt.commands`` (a run's model is rebuilt through its
``build`` and ``loading``), ``adapt.config`` and every layer below; ``adapt.routes`` reuses
``collect`` and ``along_route``."""
