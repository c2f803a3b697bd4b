"""Generated reports: markdown and CSV tables headed by the command that made them (``tables``), a
grid's results.csv and paper-layout tables (``paper_tables``) with each row's paired ΔR@1 against a
baseline (``paired``), Recall@K and loss figures (``plots``, the ``plots`` extra),
``adapt pretrain``'s curves and model card (``pretrain``), and ``make study``'s verdicts and README
(``study``, ``study_report``). Part of ``adapt.recipes`` (layer 5): may import ``adapt.recipes``,
``adapt.config`` and every layer below."""
