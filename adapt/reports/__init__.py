"""Generated reports, written from finished runs and grids: markdown and CSV tables headed by the
command that made them (``tables``), a grid's results.csv and paper-layout tables
(``paper_tables``, whose cells ``layout`` places) with each row's paired ΔR@1 against a baseline
(``paired``), Recall@K and loss figures (``plots``, the ``plots`` extra), ``adapt pretrain``'s
curves, README and model card (``pretrain_report``), and ``make study``'s verdicts
(``study_verdicts``: the measurements and the rules fixed before the runs), its README and
figures (``study_report``) and where its verdicts moved (``study_changes``). Layer 5, beside
``adapt.commands`` and ``adapt.inspect``: may import ``adapt.commands`` (a grid's cells, a run's
files) and the layers below the config; ``adapt.commands.eval`` and ``adapt.commands.pretrain``
draw their figures with it."""
