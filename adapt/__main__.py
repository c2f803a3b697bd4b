"""``python -m adapt``: the ``adapt`` command, for a checkout that was never installed and for
``torchrun -m adapt``."""

from adapt.cli import main

raise SystemExit(main())
