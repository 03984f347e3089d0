# Measured wheel signals, published by the plant (or a real vehicle) every control period.
# header.stamp = sim time t_k = k * T_s (exact integer nanoseconds).
std_msgs/Header header
float64 omega            # rad/s, measured wheel angular speed
float64 brake_pressure   # bar, measured brake pressure
float64 vehicle_speed    # m/s, measured or reference vehicle speed (used only for the slip ratio)
