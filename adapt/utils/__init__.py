"""Shared helpers with no knowledge of VPR: atomic writes and safe loading of untrusted files
(``io``), one writer per run dir or route (``lock``), confined paths (``confine``), device and
mixed-precision choices (``device``), what a command prints (``console``), the distribution and its
optional extras (``extras``), where shared data and caches live (``paths``) and the constraints
declared beside config fields (``fields``). Layer 0, beside ``adapt.errors``: may import only
``adapt.utils`` and ``adapt.errors``."""
