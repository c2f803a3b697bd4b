"""Drawing with rerun: every rerun call of the project, its entity layout and blueprints
(``rerun_views``, on plain arrays and strings), and the CLS attention of a ViT's last block
(``attention``). What to show is decided above: ``adapt.inspect`` (``adapt inspect``) and
``adapt.routes.recording`` (``adapt route localize --rerun``); ``rerun_views`` needs the ``viz``
extra. Layer 3, beside ``adapt.training`` and ``adapt.evaluation``: may import those and the layers
below (``adapt.models`` and under); never the config."""
