"""Constraints of config fields, declared beside each field (``adapt.config.schema`` and the
heads' settings dataclasses) and checked once, at load, by ``validate``.

A field carries its rules in its dataclass metadata (``rule(default, *checks)``); a failed rule
is a one-line ConfigError naming the key, the value and the rule, so a bad number stops at
load instead of deep inside a crop, an index or a schedule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from adapt.errors import ConfigError
from adapt.utils.confine import NAME, NAME_MAX


@dataclass(frozen=True)
class Check:
    # what the value must be, as the error message says it ("> 0", "in (0, 1]")
    text: str
    ok: Callable[[Any], bool]
    # the check applies to each element of a tuple, and the error names the element
    items: bool = False
    # the check bounds the value from above, so ``rule`` adds no ``fits_c_int``
    bounded: bool = False


# the largest int a field takes unless its own rule bounds it: sizes, counts and steps go to
# torch, numpy, faiss and PIL, which take them as 32-bit C ints and raise OverflowError past it
INT_MAX = 2**31 - 1


def rule(default, *checks: Check):
    """A dataclass field with ``default`` whose value must pass every check; without a check
    that bounds it from above, an int (or each int of a tuple) must also be ``fits_c_int``."""
    if not any(c.bounded for c in checks):
        checks += (fits_c_int(items=isinstance(default, tuple)),)
    return dataclasses.field(default=default, metadata={"checks": checks})


def fits_c_int(items: bool = False) -> Check:
    """At most INT_MAX, for ints only (a float or a name passes): the lower bound is each
    field's own rule."""
    text = f"<= {INT_MAX} (2**31 - 1, the largest size or count torch, faiss and PIL take)"
    return Check(text, lambda v: not isinstance(v, int) or v <= INT_MAX, items=items, bounded=True)


def at_least(lo) -> Check:
    return Check(f">= {lo}", lambda v: v >= lo)


def positive() -> Check:
    return Check("> 0", lambda v: v > 0)


def between(lo, hi, *, lo_open: bool = False, hi_open: bool = False) -> Check:
    text = f"in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    return Check(text, lambda v: (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi), bounded=True)


def either(special, check: Check) -> Check:
    """``check``, or exactly ``special`` (a sentinel such as -1 for "follow another key")."""
    return Check(f"{special} or {check.text}", lambda v: v == special or check.ok(v), bounded=check.bounded)


def each(check: Check) -> Check:
    return Check(check.text, check.ok, items=True, bounded=check.bounded)


def nonempty() -> Check:
    return Check("non-empty", lambda v: len(v) > 0)


def ordered() -> Check:
    return Check("a (low, high) pair with low <= high", lambda v: v[0] <= v[1])


def sums_to_one() -> Check:
    return Check("fractions summing to 1", lambda v: abs(sum(v) - 1.0) <= 1e-6)


def folder_name() -> Check:
    """A traversal or run name becomes a folder under its root: one safe path component."""
    return Check(
        "one folder name of letters, digits, '.', '_' and '-' (starting with a letter or digit)",
        lambda v: isinstance(v, str) and NAME.fullmatch(v) is not None and len(v) <= NAME_MAX,
    )


def _shown(value):
    return list(value) if isinstance(value, tuple) else value


def validate(obj, prefix: str = "") -> None:
    """Every field's checks, depth first through nested dataclasses; the first failure raises."""
    for f in dataclasses.fields(obj):
        value, key = getattr(obj, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            validate(value, f"{key}.")
            continue
        for check in f.metadata.get("checks", ()):
            for k, v in ((f"{key}[{i}]", x) for i, x in enumerate(value)) if check.items else ((key, value),):
                if not check.ok(v):
                    raise ConfigError(f"{k}={_shown(v)!r}: must be {check.text}")
    # the rule a dataclass states across its own fields, by their names within it
    problem = obj.cross_check() if hasattr(obj, "cross_check") else None
    if problem:
        raise ConfigError(f"{prefix}{problem}")
