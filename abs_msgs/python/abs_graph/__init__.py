"""The graph contract of the ABS stack, installed by ``abs_msgs`` beside ``abs_msgs.msg``.

Every node -- including a pluggable controller that depends on nothing but ``abs_msgs`` -- takes
its topics, QoS, stamp arithmetic and process conventions from here:

- :mod:`abs_graph.topology`: the node graph, declared once (topics, nodes, who reads what);
- :mod:`abs_graph.qos`: the QoS profiles;
- :mod:`abs_graph.stamps` and :mod:`abs_graph.timebase`: exact integer-nanosecond time;
- :mod:`abs_graph.kinematics`: the slip ratio; :mod:`abs_graph.notices`: count always, log once;
- :mod:`abs_graph.wire`: raw CDR I/O of the per-step messages;
- :mod:`abs_graph.parameters`, :mod:`abs_graph.gating`, :mod:`abs_graph.spin`,
  :mod:`abs_graph.signal_stop`: a node's parameters, start-up, spin and end.

``topology``, ``timebase``, ``kinematics`` and ``notices`` are pure Python, so the ROS-free cores
may import them; the others need rclpy.
"""
