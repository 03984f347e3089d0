name: ice_to_dry_field
description: "Ice (theta = 8.0), then dry asphalt (theta = 0.425) from x = 30 m; the field vehicle of issue 16 (K_b 15 % low, +20 % mass, 10 ms + 2 ms brake, 48-tooth wheel sensor, no speed sensor, accelerometer)"
v0: 33.33
road:
  - {from_x: 0.0, theta: 8.0}
  - {from_x: 30.0, theta: 0.425}
vehicle:
  brake_gain_nm_per_bar: 21.25
  mass_kg: 330.0
  normal_force_n: 3234.0
brake: {lag_s: 0.010, delay_s: 0.002}
sensors:
  encoder_teeth: 48
  pressure_noise_std_bar: 0.5
  vehicle_speed: false
  accelerometer: {bias_m_s2: 0.1, noise_std_m_s2: 0.05}
  seed: 7
