# Final status of a run, published once by the plant when the run ends.
# header.stamp = sim time of the last step.
uint8 REASON_STOPPED=0      # vehicle speed fell to the stop speed (v <= 0.5 m/s by default)
uint8 REASON_TIME_LIMIT=1   # the sim-time limit was reached first
uint8 REASON_ERROR=2        # the run was aborted (missing input, bad state); see detail

std_msgs/Header header
uint64 steps       # count, number of control periods simulated
uint8 reason       # enum, one of the REASON_* constants above
string detail      # free text, e.g. which input topic was silent, or the error message
float64 sim_time   # s, sim time at the end of the run
