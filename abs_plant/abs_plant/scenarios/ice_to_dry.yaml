name: ice_to_dry
description: "Ice (theta = 8.0), then dry asphalt (theta = 0.425) from x = 30 m"
v0: 33.33
road:
  - {from_x: 0.0, theta: 8.0}
  - {from_x: 30.0, theta: 0.425}
