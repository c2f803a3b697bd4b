"""One real SLURM cluster for every SLURM test of the session (tests/commands/grid/slurm_cluster.py)."""

from __future__ import annotations

import os

import pytest

from tests.commands.grid.slurm_cluster import SlurmCluster, Unavailable


@pytest.fixture(scope="session")
def slurm_cluster():
    """A one-node SLURM on localhost, its SLURM_CONF in this process's environment (and so in
    that of the processes it starts); skipped, with the reason, where the machine cannot run one."""
    try:
        cluster = SlurmCluster.start()
    except Unavailable as e:
        pytest.skip(str(e))
    saved = {k: os.environ.get(k) for k in cluster.env}
    os.environ.update(cluster.env)
    try:
        yield cluster
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        cluster.stop()
