name: wet
description: "Wet asphalt; theta = 1.667, uniform"
v0: 33.33
road:
  - {from_x: 0.0, theta: 1.667}
