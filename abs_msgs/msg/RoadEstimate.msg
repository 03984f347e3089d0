# Road-condition estimate from the theta observer, exactly one per wheel_state sample.
# header.stamp = the stamp of the wheel_state it answers (sim time).
std_msgs/Header header
float64 theta_hat          # dimensionless, estimated LuGre road parameter theta (larger = more slippery)
float64 vehicle_speed_hat  # m/s, observer's estimate of the vehicle speed
bool valid                 # true only when the observer has had enough excitation and a small residual
