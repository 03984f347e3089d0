# Vehicle-speed estimate of the road estimator, exactly one per wheel_state sample.
# header.stamp = the stamp of the wheel_state it answers (sim time).
# A car has no sensor for its own speed: this is what the slip controller uses wherever
# wheel_state.vehicle_speed is NaN (or its speed_source says so).
std_msgs/Header header
float64 vehicle_speed       # m/s, estimated vehicle speed v_hat (NaN: no estimate)
float64 vehicle_speed_std   # m/s, standard deviation of v_hat (NaN: unknown)
float64 slip_scale          # dimensionless, 1 normally; below 1 during a speed probe: the slip
                            # controller tracks slip_scale * lambda_d (the wheel visits low slip,
                            # where the tyre curve makes the vehicle speed observable)
bool valid                  # true when v_hat may be used for the slip ratio
