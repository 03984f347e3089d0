name: ice
description: "Ice; theta = 8.0, uniform"
v0: 33.33
road:
  - {from_x: 0.0, theta: 8.0}
