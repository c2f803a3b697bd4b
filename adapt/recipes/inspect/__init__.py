"""``adapt inspect``: ``collect`` gathers what a view needs from a finished run (its saved
per-query results, the queries to show, and the descriptors and patch maps recomputed for them),
``record`` decides what each view shows and writes the rerun recording through
``adapt.visualization.rerun_views``, ``describe`` writes its labels and documents, and
``along_route`` replays matching along the route for the views of it (``adapt route localize
--rerun`` draws those too). Part of ``adapt.recipes`` (layer 5): may import
``adapt.recipes``, ``adapt.config`` and every layer below."""
