"""A real one-node SLURM cluster on this machine, for the tests of ``adapt grid --launcher
slurm``: Debian's slurm-wlm and munge (installed with apt-get where they are missing and this is
root), a slurm.conf for this machine's CPUs in a temp folder, munged, slurmctld and slurmd on
localhost with their state, spool, logs and munge key in that folder, and every daemon stopped
by its PID at the end. ``SlurmCluster.start`` says why it cannot run (``Unavailable``) where
the machine is not root or has no apt-get."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

TOOLS = ("sbatch", "srun", "squeue", "sinfo", "scancel", "scontrol", "slurmctld", "slurmd", "munged")
PACKAGES = ("slurm-wlm", "munge")


class Unavailable(Exception):
    """The machine cannot run a SLURM cluster (the reason, for the test's skip)."""


def _which(tool: str) -> str | None:
    return shutil.which(tool) or shutil.which(tool, path="/usr/sbin:/usr/bin:/sbin:/bin")


def install() -> float:
    """Seconds spent installing slurm-wlm and munge (0 when they are there already)."""
    if all(_which(t) for t in TOOLS):
        return 0.0
    if os.geteuid() != 0:
        raise Unavailable(f"SLURM is not installed ({', '.join(t for t in TOOLS if not _which(t))} missing) and this is not root: no apt-get install")
    if shutil.which("apt-get") is None:
        raise Unavailable("SLURM is not installed and this machine has no apt-get")
    start = time.perf_counter()
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    argv = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *PACKAGES]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:  # a fresh machine's package lists may be missing or stale
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=600)
        done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or not all(_which(t) for t in TOOLS):
        said = (done.stderr or done.stdout).strip().splitlines()
        raise RuntimeError(f"apt-get install {' '.join(PACKAGES)} failed: {said[-1] if said else done.returncode}")
    return time.perf_counter() - start


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_line() -> str:
    """This machine as slurmd sees it (CPUs, sockets, cores, threads, memory)."""
    out = subprocess.run([_which("slurmd"), "-C"], capture_output=True, text=True, timeout=30).stdout
    line = next((x for x in out.splitlines() if x.startswith("NodeName=")), "")
    if not line:
        raise RuntimeError(f"slurmd -C printed no NodeName line: {out!r}")
    return line


CONF = """\
ClusterName=adapttest
SlurmctldHost={node}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
AuthType=auth/munge
CredType=cred/munge
# cred_expire: a requeued job waits that long (+1 s) before it may start again; 5 is the least
AuthInfo=socket={root}/munge/munge.socket,cred_expire=5
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/log/slurmctld.log
SlurmdLogFile={root}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MailProg=/bin/true
MinJobAge=600
KillWait=5
InactiveLimit=0
SlurmdTimeout=60
{node_line} NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes={node} Default=YES MaxTime=INFINITE State=UP
"""


@dataclass
class SlurmCluster:
    root: Path
    conf: Path
    node: str
    pids: dict[str, int] = field(default_factory=dict)
    install_s: float = 0.0
    start_s: float = 0.0  # from munged's start to the node idle in sinfo

    @property
    def env(self) -> dict[str, str]:
        return {"SLURM_CONF": str(self.conf)}

    def run(self, *argv: str, check: bool = True, timeout: float = 30) -> subprocess.CompletedProcess:
        return subprocess.run(list(argv), env={**os.environ, **self.env}, capture_output=True, text=True, timeout=timeout, check=check)

    @classmethod
    def start(cls) -> SlurmCluster:
        install_s = install()
        root = Path(tempfile.mkdtemp(prefix="adapt-slurm-", dir="/tmp"))  # short: socket paths
        node_line = _node_line()
        node = re.match(r"NodeName=(\S+)", node_line)[1]
        node_line = re.sub(r"\s+UpTime=\S+", "", node_line)
        for d in ("state", "spool", "log", "munge"):
            (root / d).mkdir()
        os.chmod(root / "munge", 0o700)
        key = root / "munge" / "munge.key"
        key.write_bytes(os.urandom(128))
        os.chmod(key, 0o400)
        conf = root / "slurm.conf"
        conf.write_text(CONF.format(root=root, node=node, node_line=node_line, ctld_port=_free_port(), slurmd_port=_free_port()))
        cluster = cls(root, conf, node, install_s=install_s)
        start = time.perf_counter()
        try:
            munge = root / "munge"
            cluster._daemon(
                "munged",
                [
                    _which("munged"),
                    "--force",
                    f"--socket={munge / 'munge.socket'}",
                    f"--key-file={key}",
                    f"--pid-file={munge / 'munged.pid'}",
                    f"--log-file={munge / 'munged.log'}",
                    f"--seed-file={munge / 'munged.seed'}",
                ],
                munge / "munged.pid",
            )
            cluster._daemon("slurmctld", [_which("slurmctld"), "-c", "-f", str(conf)], root / "slurmctld.pid")
            cluster._daemon("slurmd", [_which("slurmd"), "-f", str(conf)], root / "slurmd.pid")
            cluster._wait_idle()
        except BaseException:
            cluster.stop()
            raise
        cluster.start_s = time.perf_counter() - start
        return cluster

    def _daemon(self, name: str, argv: list[str], pid_file: Path, timeout: float = 20) -> None:
        """Start a daemon that forks into the background, and read its PID from its file."""
        done = subprocess.run(argv, env={**os.environ, **self.env}, capture_output=True, text=True, timeout=timeout)
        if done.returncode != 0:
            raise RuntimeError(f"{name} did not start: {(done.stderr or done.stdout).strip()}")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = pid_file.read_text().strip() if pid_file.is_file() else ""
            if text.isdigit():
                self.pids[name] = int(text)
                return
            time.sleep(0.05)
        raise RuntimeError(f"{name} wrote no PID to {pid_file}; its log: {self.log_tail()}")

    def _wait_idle(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        state = ""
        while time.monotonic() < deadline:
            state = self.run("sinfo", "-h", "-n", self.node, "-o", "%T", check=False).stdout.strip()
            if state == "idle":
                return
            time.sleep(0.1)
        raise RuntimeError(f"node {self.node} is {state or 'unknown'} after {timeout:.0f} s, not idle; {self.log_tail()}")

    def log_tail(self) -> str:
        tails = []
        for log in ("log/slurmctld.log", "log/slurmd.log", "munge/munged.log"):
            with contextlib.suppress(OSError):
                tails.append(f"{log}: " + " | ".join((self.root / log).read_text().splitlines()[-3:]))
        return "; ".join(tails)

    def stop(self) -> None:
        """Cancel every job, then stop slurmd, slurmctld and munged by their PIDs."""
        if "slurmctld" in self.pids:
            self.run("scancel", "--full", "--user", "root", check=False)
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and self.run("squeue", "-h", "-o", "%i", check=False).stdout.strip():
                time.sleep(0.2)
        for name in ("slurmd", "slurmctld", "munged"):
            pid = self.pids.pop(name, None)
            if pid is not None:
                _stop(pid)
        shutil.rmtree(self.root, ignore_errors=True)


def _running(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def _stop(pid: int, timeout: float = 15) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    while _running(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    if _running(pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
