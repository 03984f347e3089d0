"""Shared fixtures of tests/: graph tests use ``ros_graph``; see tests/support/ros_harness.py
and README.md (Tests).

Tiers: every test carries exactly one of the markers ``unit``, ``graph`` and ``slow``; the
check lives in the repository's root conftest.py, so it covers the packages' test/ folders too.
``scripts/test.sh -m unit`` runs the quick tier; plain ``scripts/test.sh`` (and CI) runs
everything.

Shared helpers live in ``tests/support/`` (``from support.<module> import ...``; pytest puts
the folder of this conftest.py on the path), never in a test module.  ROS-free tests (the
pure-Python cores) need nothing from here: the harness is imported only by the fixtures that use
it.  Fixtures that need ROS fail -- they never skip -- when rclpy or the overlay is missing: run
the suite with scripts/test.sh, which sets up and sources scripts/env.sh first.
"""

from __future__ import annotations

import pytest


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the item, so fixtures can tell whether the test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'rep_{report.when}', report)


def _failed(request) -> bool:
    return any(getattr(request.node, f'rep_{when}', None) is not None
               and getattr(request.node, f'rep_{when}').failed for when in ('setup', 'call'))


def _require_ros():
    try:
        import abs_graph  # noqa: F401
        import abs_msgs.msg  # noqa: F401
        import rclpy  # noqa: F401
    except ImportError as error:
        pytest.fail(f'ROS environment missing ({error}); run the tests with scripts/test.sh '
                    '(or source scripts/env.sh first)', pytrace=False)


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID in 1..101 leased for this test alone (also set in os.environ)."""
    from support.ros_harness import DomainLease

    lease = DomainLease.acquire()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(lease.domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def ros_graph(request, tmp_path, ros_domain, monkeypatch):
    """RosGraph on the test's private domain: start()/stop() node processes, a probe node,
    wait_for_matched(), spin_until(). Teardown stops everything; on failure it prints the logs."""
    _require_ros()
    from support.ros_harness import RosGraph

    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'ros_log'))
    graph = RosGraph(tmp_path, ros_domain)
    try:
        yield graph
    finally:
        try:
            graph.close()
        finally:
            if _failed(request) and graph.processes:
                print(f'ROS_DOMAIN_ID={graph.domain_id}; logs of the started processes:')
                print(graph.logs())
