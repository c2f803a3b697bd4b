"""What a command touched (a tree snapshot), and a second process that holds a folder's lock,
as a concurrent adapt command would."""

from __future__ import annotations

import os
import subprocess
import sys
from contextlib import contextmanager

import pytest

from adapt.utils.paths import REPO_ROOT

HOLD = "import sys\nfrom adapt.utils.lock import exclusive\nwith exclusive(sys.argv[1]):\n    print('held', flush=True)\n    sys.stdin.read()\n"


def tree_of(root) -> dict[str, tuple[int, int]]:
    """Every path under ``root``, files with their size and mtime: what a command wrote or
    deleted. A folder's own mtime is left out: the up-front writability probe creates and
    removes a temp file in the out dir, which changes nothing in it."""
    out = {}
    for dirpath, dirs, files in os.walk(root):
        for n in dirs:
            out[os.path.relpath(os.path.join(dirpath, n), root)] = (-1, -1)
        for n in files:
            p = os.path.join(dirpath, n)
            st = os.lstat(p)
            out[os.path.relpath(p, root)] = (st.st_size, st.st_mtime_ns)
    return out


@contextmanager
def held(folder):
    """Hold ``folder``'s lock from another process (``adapt.utils.lock`` only: no torch import);
    yields that process."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture
def hold():
    return held
