# Desired slip ratio from the mapping net, exactly one per road_estimate sample.
# header.stamp = the stamp of the road_estimate / wheel_state pair it answers (sim time).
std_msgs/Header header
float64 slip_ratio   # dimensionless (0..1), desired slip ratio lambda_d
