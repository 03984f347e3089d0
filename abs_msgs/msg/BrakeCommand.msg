# Brake actuator command from the slip controller, exactly one per wheel_state sample.
# header.stamp = the stamp of the wheel_state it answers (sim time).
std_msgs/Header header
float64 pressure_rate   # bar/s, commanded brake pressure rate u = dP/dt
