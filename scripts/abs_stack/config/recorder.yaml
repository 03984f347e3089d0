# Defaults of the recorder node (abs_stack.recorder).
recorder:
  ros__parameters:
    # after run_status: close the bag once nothing arrived for this long even if a per-step
    # topic is short (a node died) or a writer is still there, s
    drain_idle_s: 2.0
    # wall time between writing out the open chunk (bounds what a killed recorder loses), s
    flush_period_s: 0.5
    # JSON file rewritten with the run's latest plant_state (sim time, speed, distance, steps;
    # abs_stack.progress) while the run goes on; empty: none (run_stack sets one in the run folder)
    progress_file: ""
    # wall time between rewrites of progress_file, s
    progress_period_s: 0.5
