name: dry
description: "Dry asphalt: the report's example road; theta = 0.425, uniform"
v0: 33.33
road:
  - {from_x: 0.0, theta: 0.425}
