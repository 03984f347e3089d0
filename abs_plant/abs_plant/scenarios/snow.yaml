name: snow
description: "Packed snow; theta = 4.0, uniform"
v0: 33.33
road:
  - {from_x: 0.0, theta: 4.0}
