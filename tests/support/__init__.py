"""Shared helpers of the test suite; test modules import them from here, never from each other.

* ``ros_harness``: node processes on a leased ROS domain and a probe node (the ``ros_graph`` /
  ``ros_domain`` fixtures of ``tests/conftest.py`` use it); ``HELPERS`` is this folder.
* ``echo_node.py``, ``scripted_controller.py``: node scripts the graph tests start as processes.
* ``realtime_permission``: whether a child may have SCHED_FIFO, and a preexec_fn taking it away.
* ``synthetic_bags``: a made-up braking run with known metrics, written as a recorder-like bag.
* ``recorded_runs``: a complete run_stack.sh recording of a short stop (made again if short).

``tests/`` has no ``__init__.py``, so pytest's default (rootdir-based) import mode makes this
folder importable and ``from support.<module> import ...`` works from every test module; the
packages under test come from the colcon overlay that ``scripts/env.sh`` sources.
"""
