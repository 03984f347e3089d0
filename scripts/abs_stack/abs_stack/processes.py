"""Node processes of the graph: where their executables and shipped parameters are, how one is
started and stopped, and what a failed one said.

run_stack and the re-simulation start the nodes of :mod:`abs_graph.topology` through here, so
both find them the same way: through the ament index of the sourced workspace (what ``ros2 run``
does), not through paths into the source tree.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix, \
    get_package_share_directory

from abs_graph.topology import Node

#: SIGINT to a node's process group, then SIGTERM, then SIGKILL, each with its wait, s.
STOP_SIGNALS = ((signal.SIGINT, 3.0), (signal.SIGTERM, 1.0), (signal.SIGKILL, 1.0))
#: Runs a node with SIGTERM as its parent-death signal (util-linux setpriv, then exec), so even a
#: parent killed outright (SIGKILL, no clean-up) leaves no node behind.  Without setpriv the
#: parent's clean-up on exit, error and signals still stops every node.
_SETPRIV = shutil.which("setpriv")
PDEATHSIG_PREFIX = [_SETPRIV, "--pdeathsig", "TERM", "--"] if _SETPRIV else []


class NodeNotInstalled(Exception):
    """A node's package or executable is not in the sourced workspace."""


def node_executable(node: Node) -> Path:
    """The installed console script of ``node`` (``<prefix>/lib/<package>/<executable>``)."""
    try:
        prefix = Path(get_package_prefix(node.package))
    except PackageNotFoundError as error:
        raise NodeNotInstalled(f"package {node.package} is not installed (run scripts/setup.sh "
                               "and source scripts/env.sh)") from error
    executable = prefix / "lib" / node.package / node.executable
    if not executable.is_file():
        raise NodeNotInstalled(f"{executable} is missing: run scripts/setup.sh")
    return executable


def shipped_parameter_file(node: Node) -> Path:
    """Path of ``node``'s installed parameter file."""
    try:
        return Path(get_package_share_directory(node.package)) / node.config
    except PackageNotFoundError as error:
        raise NodeNotInstalled(f"package {node.package} is not installed") from error


def shipped_parameters(node: Node) -> dict:
    """The ``ros__parameters`` of ``node``'s shipped parameter file."""
    text = shipped_parameter_file(node).read_text()
    return yaml.safe_load(text)[node.name]["ros__parameters"]


#: How a faulthandler dump begins: its timer fired (abs_graph.spin's teardown watchdog) or the
#: interpreter crashed.
FAULTHANDLER_HEADERS = ("Timeout (", "Fatal Python error")


@dataclass
class NodeProcess:
    """One node process.

    Attributes:
        name: the node's name (used in messages and log names).
        argv: the command line.
        log_path: where its stdout and stderr go.
        preexec: run in the child before exec (e.g. the scheduling policy), or None.
        popen: the running process, once started.
        policy: the scheduling policy it got ("SCHED_FIFO 10", "SCHED_OTHER"), once started.
    """

    name: str
    argv: list[str]
    log_path: Path
    preexec: Callable[[], object] | None = None
    popen: subprocess.Popen | None = None
    policy: str = ""

    def start(self, env: dict[str, str] | None = None) -> None:
        """Start it in a process group of its own (so a Ctrl-C in the terminal reaches only the
        parent, which then stops the nodes in order), stdin closed, output to ``log_path``.
        """
        with open(self.log_path, "wb") as log:
            self.popen = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=log,
                                          stderr=subprocess.STDOUT, env=env,
                                          start_new_session=True, preexec_fn=self.preexec)

    def last_error(self) -> str | None:
        """What a node said last as it failed, from its log, or None: the message of its last
        ``[ERROR]`` line, the exception line of a Python traceback, or the first line of a
        ``faulthandler`` dump (its teardown watchdog) with the frame it stopped in, whichever
        comes last.
        """
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return None
        said = None
        for index, line in enumerate(lines):
            if "[ERROR]" in line:
                said = line.split("]: ", 1)[-1]
            elif line.startswith("Traceback (most recent call last)"):
                # The exception is the first line after the frames, which are indented.
                said = next((later for later in lines[index + 1:]
                             if later and not later[0].isspace()), line)
            elif line.startswith(FAULTHANDLER_HEADERS):
                frames = [later.strip() for later in lines[index + 1:index + 4]
                          if later.strip().startswith("File ")]
                said = line + (f" in {frames[0]}" if frames else "")
        return said

    def teardown_hung(self) -> bool:
        """Whether its log has the dump of abs_graph.spin's teardown watchdog: its rclpy teardown
        hung and the process was ended with the exit code of its run.
        """
        try:
            return any(line.startswith(FAULTHANDLER_HEADERS[0])
                       for line in self.log_path.read_text(errors="replace").splitlines())
        except OSError:
            return False

    def warn_if_teardown_hung(self, who: str, after: str) -> None:
        """One warning line on stderr, ``who`` first, if :meth:`teardown_hung`; ``after``
        says after what ("the run").
        """
        if self.teardown_hung():
            print(f"{who}: warning: node '{self.name}' hung in its rclpy teardown after {after} "
                  f"and was ended by its watchdog (log: {self.log_path})", file=sys.stderr)

    def stop(self) -> None:
        """SIGINT to the group, then SIGTERM, then SIGKILL; returns when it is gone."""
        for sig, wait_s in STOP_SIGNALS:
            if self.popen.poll() is not None:
                break
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)  # stragglers of the group
        except (ProcessLookupError, PermissionError):
            pass
        self.popen.wait()

    def describe(self) -> str:
        """'name (pid N, running | exit code C | killed by SIGNAME)'."""
        code = self.popen.poll()
        if code is None:
            return f"{self.name} (pid {self.popen.pid}, running)"
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        return f"{self.name} (pid {self.popen.pid}, {how})"

    def log_tail(self, lines: int = 5) -> str:
        """The last lines of its log, indented, for an error message."""
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n    ".join(text[-lines:])


def wait_all(processes: list[NodeProcess], timeout_s: float) -> list[NodeProcess]:
    """Wait for every process to exit by itself; returns those still running after timeout_s."""
    deadline = time.monotonic() + timeout_s
    for process in processes:
        try:
            process.popen.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    return [p for p in processes if p.popen.poll() is None]


def clean_shared_memory() -> None:
    """Remove the Fast DDS shared-memory segments of processes that no longer exist (a killed
    node leaves its segments behind); segments in use are left alone.
    """
    fastdds = shutil.which("fastdds")
    if fastdds:
        subprocess.run([fastdds, "shm", "clean"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=False, timeout=30)
