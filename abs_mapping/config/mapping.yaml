# Parameters of the mapping node (abs_mapping/mapping_node.py), with their defaults.
# The plant parameters the weights file is checked against (wheel_radius_m, tire.*) default to
# the pinned VehicleParameters; a run that changes them sets them for every node under `/**:`.
mapping:
  ros__parameters:
    # matched subscribers of the output topic to wait for before subscribing to the inputs
    # (1: the next node; run_stack.sh sets 2, the recorder being the second; 0: do not wait)
    expected_subscribers: 1
    weights_file: ""            # "" = abs_mapping/data/mapping_net.npz shipped in the package
    fallback_slip_ratio: 0.06   # while the estimate is not valid / an input is NaN; < lambda* of every road up to 33.33 m/s
    conservative_reference: true  # not valid but theta_hat falling (from theta_max): max(fallback, M(theta_hat, omega))
    slip_ratio_min: 0.03        # clip range of the published slip reference
    slip_ratio_max: 0.9
    pairing_buffer_size: 32     # stamps held while pairing road_estimate with wheel_state
    diagnostics_period_s: 0.1   # sim time between two /diagnostics messages, s
    expected_diagnostics_subscribers: 0   # /diagnostics readers to wait for as well (run_stack: 1, the recorder)
    input_timeout_s: 0.0        # wall time without input (after the first) that ends the node with exit 1; run_stack: 5; 0 = never
