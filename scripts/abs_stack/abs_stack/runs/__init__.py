"""The ROS-free library of runs: a run as arrays, its metrics, and the one-process loop.

- :mod:`abs_stack.runs.data`: :class:`~abs_stack.runs.data.RunData` and its series, one per
  per-step topic of :mod:`abs_graph.topology`;
- :mod:`abs_stack.runs.metrics`: stop, locked time, slip RMS, theta_hat settling, the ideal stop
  and the summary of a run;
- :mod:`abs_stack.runs.one_process`: the graph's cores stepped in one process, bit for bit as
  the graph steps them, and the oracle run.

Nothing here imports rclpy or rosbags (a test holds it to that): a recorded bag becomes a
RunData through :mod:`abs_stack.bag_reader`, a simulated run without either.
"""
