"""Replay and re-simulation of a recorded run (docs/design.md §6).

Replay publishes the messages of a rosbag2 bag as they were recorded (serialised bytes, graph QoS)
at their recorded sim times (each message's log time, which the recorder sets to its header
stamp), paced on the wall clock and scaled by ``--rate``; ``/clock`` is one of the recorded
topics, so nodes on sim time follow the bag.  Topics without messages get no publisher.  The
options mirror ``ros2 bag play`` (``--topics`` selects every published topic, /clock included)::

    scripts/replay.sh BAG [--rate R] [--topics T ...] [--loop] [--start-offset S]
                          [--wait-for-subscribers N] [--start-timeout S] [--ros-args ...]

Re-simulation (``--resim``) is an open-loop regression check of the nodes: it starts fresh
estimator, mapping and controller processes (the shipped parameter files, then ``--ros-args-file``)
and feeds them the recorded ``wheel_state`` (with its ``/clock``) in lockstep -- a sample goes out
only once ``road_estimate``, ``slip_reference`` and ``brake_command`` of the previous one arrived.
An in-process :class:`abs_stack.recorder.Recorder` writes the fed and the answered messages to
``DIR/bag`` and is also what sees the answers, so each node's output has exactly the two readers
that ``expected_subscribers:=2`` waits for (the next node and the recorder).  Then a RunStatus
ends the nodes, and the answers are compared with the original bag by stamp: the largest absolute
difference of every float field and the stamps missing on either side, per topic, printed and
written to ``DIR/resim_report.json``.  On the same code and parameters every difference is 0
(the graph is deterministic); with ``--ros-args-file`` it shows what a change does to the outputs.
It says nothing about braking: the recorded wheel came from the old commands.

    scripts/replay.sh BAG --resim [--out DIR] [--ros-args-file YAML] [--answer-timeout S]
                                  [--start-timeout S]

Exit codes: 0 done (replay: also after Ctrl-C / SIGTERM; resim: every sample was answered, the
differences are reported, not judged); 1 a failure while running (replay: no subscriber matched
in time; resim: a node died, fell silent or did not exit); 2 bad input (a path that is not a
readable bag, bad options, an unusable --out), reported before anything is published or started;
128 + signal number (130 Ctrl-C, 143 SIGTERM) a re-simulation interrupted (every node it started
is stopped, the bag closed and the partial report written).

The package's modules, one job each: :mod:`~abs_stack.replay.bag` (opening a bag, its topics),
:mod:`~abs_stack.replay.play` (paced replay), :mod:`~abs_stack.replay.resim` (the
re-simulation: processes, feed, lockstep, run), :mod:`~abs_stack.replay.compare` (answers
against the original bag) and :mod:`~abs_stack.replay.cli` (the command line).
"""
