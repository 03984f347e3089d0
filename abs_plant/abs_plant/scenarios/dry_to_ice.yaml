name: dry_to_ice
description: "Dry asphalt (theta = 0.425), then ice (theta = 8.0) from x = 10 m"
v0: 33.33
road:
  - {from_x: 0.0, theta: 0.425}
  - {from_x: 10.0, theta: 8.0}
