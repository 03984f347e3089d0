"""Test harness for graph tests: real node processes on a private DDS domain, plus a probe node.

Used through the fixtures in ``tests/conftest.py`` (``ros_graph``, ``ros_domain``); see README.md
("Tests") for an example.  The node scripts it runs for tests (``echo_node.py``,
``scripted_controller.py``) lie beside it, in ``HELPERS``.  What it guarantees:

* Isolation.  Every test leases its own ``ROS_DOMAIN_ID`` in 1..101 (the range that is safe for
  Fast DDS on Linux: its UDP ports stay below the ephemeral range).  The lease is an exclusive
  ``flock`` on ``<tmp>/abs_ros_domains/<id>.lock``, so concurrent pytest sessions on the same
  machine (other checkouts, other engineers, CI) never share a domain while both are alive; the
  search starts at ``(pid * 37 + n) % 101 + 1`` for the n-th lease of this process, so
  consecutive tests also avoid reusing a domain whose last participants are still going away.
  A domain whose RTPS UDP ports are bound by anyone (a process that does not take leases, e.g.
  a stack started by hand with ROS_DOMAIN_ID set) is skipped too.
  Discovery is LOCALHOST and ROS_LOG_DIR lies in the test's ``tmp_path``.
* Processes.  ``start()`` launches a node in its own process group (``start_new_session``) with
  stdout/stderr captured to files in ``tmp_path`` and a parent-death signal (setpriv), so
  nothing outlives the test run.  ``stop()`` (and teardown, always, even when the test failed)
  sends SIGINT to the group, waits, then escalates to SIGTERM and SIGKILL.
* No fixed sleeps.  The probe node lives in an rclpy context of its own, created with the
  test's domain id; ``wait_for_matched`` polls the probe's graph view, ``wait_for_subscribers`` /
  ``wait_for_publishers`` poll a probe publisher's / subscription's matched count, and
  ``spin_until`` spins the probe until a condition holds -- each with a timeout, and each fails
  early, with the captured logs, when a started process dies.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from abs_stack.domains import DomainLease, domain_ports_in_use  # noqa: F401 (re-export)

REPO = Path(__file__).resolve().parents[2]  # tests/support/ros_harness.py
INSTALL = REPO / 'ros2_ws' / 'install'
HELPERS = Path(__file__).resolve().parent  # tests/support: the helper node scripts


class HarnessError(AssertionError):
    """A graph condition was not met in time, or a node process died (an assertion failure)."""


def ros_env(domain_id: int, log_dir: Path, base: dict | None = None) -> dict:
    """Environment of a node process: the caller's (venv + overlay from env.sh) on `domain_id`."""
    env = dict(os.environ if base is None else base)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
        'ROS_LOG_DIR': str(log_dir),
        'PYTHONUNBUFFERED': '1',
    })
    env.pop('ROS_STATIC_PEERS', None)
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; the range above replaces it
    return env


# --- executables -------------------------------------------------------------------------------
def console_script(package: str, name: str) -> Path:
    """Path of an installed console script: ros2_ws/install/<package>/lib/<package>/<name>."""
    path = INSTALL / package / 'lib' / package / name
    if not path.is_file():
        raise HarnessError(f'{path} does not exist: is {package} built (scripts/setup.sh), and '
                           f'does its setup.py declare the console script {name!r}?')
    return path


def _command(what, args: Sequence[str]) -> list[str]:
    """argv for `what`: (package, script), a .py file, or an executable path."""
    if isinstance(what, tuple):
        path = console_script(*what)
    else:
        path = Path(what)
        if not path.is_file():
            raise HarnessError(f'{path} does not exist')
    with open(path, 'rb') as f:
        first_line = f.readline()
    # Python scripts (console scripts included) run with this interpreter: no shebang lookups.
    if path.suffix == '.py' or (first_line.startswith(b'#!') and b'python' in first_line):
        return [sys.executable, str(path), *map(str, args)]
    return [str(path), *map(str, args)]


# Parent-death signal without a preexec_fn (unsafe in a process with DDS threads): util-linux's
# setpriv sets it and execs the node, so the node keeps setpriv's pid.  Best effort: without
# setpriv, teardown and the atexit hook below still end every group.
_SETPRIV = shutil.which('setpriv')
_PDEATHSIG_PREFIX = [_SETPRIV, '--pdeathsig', 'TERM', '--'] if _SETPRIV else []
_started: list[subprocess.Popen] = []


@atexit.register
def _kill_leftover_groups() -> None:
    """Last resort (e.g. an interrupted session): SIGKILL the group of every unreaped leader."""
    for popen in _started:
        if popen.poll() is None:  # not reaped, so its pid (= pgid) cannot have been reused
            try:
                os.killpg(popen.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


@dataclass
class NodeProcess:
    """A started node: its Popen, its name and its captured output files."""

    name: str
    argv: list[str]
    popen: subprocess.Popen
    stdout_path: Path
    stderr_path: Path
    stopped: bool = False
    expected_exit: bool = False  # set by the test when the node is meant to end by itself
    signals_sent: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self):
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors='replace')

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors='replace')

    def wait(self, timeout: float) -> int:
        """Wait for the node to end by itself; returns its exit code (raises on timeout)."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise HarnessError(f'{self.name} did not exit within {timeout} s') from None

    def describe(self) -> str:
        rc = self.returncode
        state = 'running' if rc is None else f'exit code {rc}'
        sent = f', sent {"/".join(self.signals_sent)}' if self.signals_sent else ''
        return f'{self.name} (pid {self.pid}, {state}{sent}): {" ".join(self.argv)}'

    def logs(self) -> str:
        return (f'===== {self.describe()}\n'
                f'----- stdout ({self.stdout_path})\n{self.stdout()}'
                f'----- stderr ({self.stderr_path})\n{self.stderr()}')


# --- the graph ---------------------------------------------------------------------------------
class RosGraph:
    """Node processes and a probe node on one private domain (see the module docstring)."""

    def __init__(self, tmp_path: Path, domain_id: int):
        self.tmp_path = Path(tmp_path)
        self.domain_id = domain_id
        self.log_dir = self.tmp_path / 'ros_log'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.processes: list[NodeProcess] = []
        self._context = None
        self._node = None
        self._executor = None

    # -- processes ------------------------------------------------------------------------------
    def env(self, **extra: str) -> dict:
        env = ros_env(self.domain_id, self.log_dir)
        env.update({k: str(v) for k, v in extra.items()})
        return env

    def start(self, what, args: Iterable = (), name: str | None = None,
              env: dict | None = None, cwd: Path | None = None) -> NodeProcess:
        """Start a node process.

        what: ``(package, console_script)`` from the overlay, a ``.py`` file (run with this
        interpreter), or an executable path.  args: its argv, e.g.
        ``['--ros-args', '-p', 'rate:=1000', '-r', '__node:=plant']``.  env: extra variables.
        """
        argv = _command(what, list(args))
        if name is None:
            name = what[1] if isinstance(what, tuple) else Path(what).stem
        index = len(self.processes)
        stdout_path = self.tmp_path / f'{index:02d}_{name}.stdout.log'
        stderr_path = self.tmp_path / f'{index:02d}_{name}.stderr.log'
        with open(stdout_path, 'wb') as out, open(stderr_path, 'wb') as err:
            popen = subprocess.Popen(
                _PDEATHSIG_PREFIX + argv, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                env=self.env(**(env or {})), cwd=str(cwd or self.tmp_path),
                start_new_session=True)
        _started.append(popen)
        proc = NodeProcess(name, argv, popen, stdout_path, stderr_path)
        self.processes.append(proc)
        return proc

    def stop(self, proc: NodeProcess, sigint_timeout: float = 5.0,
             sigterm_timeout: float = 3.0) -> int:
        """SIGINT to the process group, wait; then SIGTERM, then SIGKILL. Returns the exit code."""
        proc.stopped = True
        for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                             (signal.SIGKILL, 5.0)):
            if proc.popen.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)  # pgid == pid (start_new_session)
            except ProcessLookupError:
                break
            proc.signals_sent.append(sig.name)
            try:
                proc.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        # The leader may be gone while other members of its group are not.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return proc.popen.wait(5.0)

    def stop_all(self) -> None:
        for proc in reversed(self.processes):
            if not proc.stopped:
                self.stop(proc)

    def check_alive(self) -> None:
        """Fail (with logs) if a started process ended that was neither stopped nor expected to."""
        for proc in self.processes:
            if not proc.stopped and not proc.expected_exit and not proc.alive():
                raise HarnessError(f'{proc.describe()} died unexpectedly\n{proc.logs()}')

    def logs(self) -> str:
        return '\n'.join(proc.logs() for proc in self.processes)

    # -- probe node -----------------------------------------------------------------------------
    @property
    def node(self):
        """The probe node (rclpy), in a context of its own on this graph's domain."""
        if self._node is None:
            import rclpy
            from rclpy.context import Context
            from rclpy.executors import SingleThreadedExecutor

            os.environ['ROS_DOMAIN_ID'] = str(self.domain_id)
            self._context = Context()
            rclpy.init(context=self._context, domain_id=self.domain_id)
            self._node = rclpy.create_node(f'probe_{os.getpid()}', context=self._context)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self._node)
        return self._node

    def spin_once(self, timeout_sec: float = 0.02) -> None:
        self.node  # noqa: B018 - creates the probe on first use
        self._executor.spin_once(timeout_sec=timeout_sec)

    def spin_until(self, condition: Callable[[], bool], timeout: float,
                   what: str | Callable[[], str]) -> None:
        """Spin the probe until condition() is true; HarnessError after `timeout` s of wall time.

        `what` names the awaited condition in the error (a callable is evaluated at the timeout,
        so it can say what is still missing)."""
        deadline = time.monotonic() + timeout
        while not condition():
            self.check_alive()
            if time.monotonic() > deadline:
                what = what() if callable(what) else what
                raise HarnessError(f'timed out after {timeout} s waiting for {what}; '
                                   f'{self.describe_graph()}')
            self.spin_once(0.02)

    def describe_graph(self) -> str:
        """The nodes and topics the probe sees (for failure messages)."""
        try:
            nodes = sorted(f'{ns.rstrip("/")}/{name}'
                           for name, ns in self.node.get_node_names_and_namespaces())
            topics = sorted(f'{t} (pub {self.node.count_publishers(t)}, sub '
                            f'{self.node.count_subscribers(t)})'
                            for t, _ in self.node.get_topic_names_and_types())
        except Exception as error:  # noqa: BLE001 - diagnostics only
            return f'graph not readable: {error}'
        return (f'domain {self.domain_id}: nodes {nodes}; topics {topics}; '
                f'UDP ports of the domain bound: {domain_ports_in_use(self.domain_id)}')

    def wait_for_matched(self, topic: str, publishers: int | None = None,
                         subscribers: int | None = None, timeout: float = 10.0) -> None:
        """Wait until the graph has >= `publishers` publishers and >= `subscribers` subscribers
        on `topic` (as the probe sees the graph; the probe's own endpoints count too)."""
        node = self.node

        def ok():
            return ((publishers is None or node.count_publishers(topic) >= publishers)
                    and (subscribers is None or node.count_subscribers(topic) >= subscribers))

        self.spin_until(ok, timeout, f'{topic}: publishers >= {publishers}, subscribers >= '
                        f'{subscribers} (now {node.count_publishers(topic)}, '
                        f'{node.count_subscribers(topic)})')

    def wait_for_endpoint(self, topic: str, node_name: str, kind: str = 'subscription',
                          timeout: float = 10.0) -> None:
        """Wait until the node named `node_name` (any namespace) has a `kind` ('subscription' or
        'publisher') on `topic` -- unlike the plain counts, this cannot be satisfied by some
        other participant of the domain."""
        node = self.node
        full = topic if topic.startswith('/') else '/' + topic
        info = {'subscription': node.get_subscriptions_info_by_topic,
                'publisher': node.get_publishers_info_by_topic}[kind]
        self.spin_until(lambda: any(e.node_name == node_name for e in info(full)), timeout,
                        f'a {kind} of node {node_name!r} on {full}')

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 10.0) -> None:
        """Wait until a probe publisher is matched with >= count subscriptions (endpoint-level:
        after this, a reliable message is not lost to discovery)."""
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                        f'{count} subscriber(s) matched on {publisher.topic_name}')

    def wait_for_publishers(self, subscription, count: int = 1, timeout: float = 10.0) -> None:
        """Wait until a probe subscription is matched with >= count publishers."""
        self.spin_until(lambda: subscription.get_publisher_count() >= count, timeout,
                        f'{count} publisher(s) matched on {subscription.topic_name}')

    def publisher(self, msg_type, topic: str, qos=None):
        """A probe publisher (graph QoS by default)."""
        from abs_graph.qos import graph_qos
        return self.node.create_publisher(msg_type, topic, qos or graph_qos())

    def collect(self, msg_type, topic: str, qos=None) -> tuple[object, list]:
        """A probe subscription appending every message to a list; returns (subscription, list)."""
        from abs_graph.qos import graph_qos
        received: list = []
        sub = self.node.create_subscription(msg_type, topic, received.append, qos or graph_qos())
        return sub, received

    def call(self, client, request, timeout: float = 30.0):
        """Call a service through the probe (waiting for it first) and return the response."""
        self.spin_until(client.service_is_ready, timeout, f'the service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'a response from {client.srv_name}')
        return future.result()

    def set_parameters(self, node_name: str, values: dict) -> list:
        """``ros2 param set`` through the node's ``set_parameters`` service: one request with
        every name -> value of ``values``; returns the SetParametersResult of each, in order."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.node.create_client(SetParameters, f'{node_name}/set_parameters')
        try:
            request = SetParameters.Request(parameters=[
                Parameter(name, value=value).to_parameter_msg()
                for name, value in values.items()])
            return list(self.call(client, request).results)
        finally:
            self.node.destroy_client(client)

    def get_parameters(self, node_name: str, *names: str) -> list:
        """The current values of ``names`` on a node (``get_parameters`` service), in order."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        client = self.node.create_client(GetParameters, f'{node_name}/get_parameters')
        try:
            response = self.call(client, GetParameters.Request(names=list(names)))
            return [parameter_value_to_python(value) for value in response.values]
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        """Stop every process, then destroy the probe and its context."""
        try:
            self.stop_all()
        finally:
            if self._node is not None:
                import rclpy
                self._executor.shutdown()
                self._node.destroy_node()
                rclpy.shutdown(context=self._context)
                self._node = self._executor = self._context = None
