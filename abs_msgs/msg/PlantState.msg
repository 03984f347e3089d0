# Ground truth of the simulated quarter vehicle (not available to a real ABS; for recording
# and evaluation only). header.stamp = sim time t_k.
std_msgs/Header header
float64 vehicle_speed          # m/s, true vehicle speed v
float64 omega                  # rad/s, true wheel angular speed
float64 slip_ratio             # dimensionless, true slip ratio lambda = (v - R*omega)/v
float64 bristle_deflection     # m, LuGre bristle deflection z
float64 brake_pressure         # bar, true brake pressure P
float64 theta                  # dimensionless, true road parameter theta at the current position
float64 friction_coefficient   # dimensionless, mu = -F/F_z
float64 distance               # m, distance travelled since t = 0
