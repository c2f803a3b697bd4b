"""Evaluation of a model on a route: batched descriptor extraction with its on-disk cache
(``extract``), FAISS search (``search``), the one Recall@K that decides a correct retrieval
(``recall``), descriptors -> search -> Recall@K and per-query results (``evaluate``), the
route, map and queries an evaluation reads (``target``) and the paired significance of a
Recall@1 difference (``stats``). Plain arguments
only: ``adapt.commands.eval`` is the entry point that reads the config. Layer 3, beside
``adapt.training`` and ``adapt.visualization``: may import those and the layers below
(``adapt.models``, ``adapt.losses``, ``adapt.deploy``, ``adapt.data``, ``adapt.augment``,
``adapt.synth``, ``adapt.utils``, ``adapt.errors``)."""
