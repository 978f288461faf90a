name: ward
description: >
  An 8 m x 6 m hospital ward: ten landmarks from a 0.3 m exit sign to a 2 m shelf, four of them
  mounted on the walls.
units: m
floor:
  width: 8.0
  depth: 6.0
  wall_height: 2.8
landmarks:
  - {class: exit_sign,      x: 4.0,  y: 5.97, z: 2.1, width: 0.40, depth: 0.04, height: 0.30, yaw: 0,  mount: wall}
  - {class: clock,          x: 0.02, y: 4.6,  z: 1.9, width: 0.35, depth: 0.04, height: 0.35, yaw: 90, mount: wall}
  - {class: hand_sanitizer, x: 7.98, y: 3.8,  z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 270, mount: wall}
  - {class: poster,         x: 3.4,  y: 0.02, z: 1.2, width: 0.60, depth: 0.04, height: 0.80, yaw: 180, mount: wall}
  - {class: shelf,          x: 0.25, y: 2.4,  z: 0.0, width: 1.20, depth: 0.45, height: 2.00, yaw: 90}
  - {class: bed,            x: 1.9,  y: 0.95, z: 0.0, width: 2.00, depth: 0.90, height: 0.60, yaw: 180}
  - {class: fridge,         x: 7.6,  y: 5.55, z: 0.0, width: 0.60, depth: 0.60, height: 1.80, yaw: 0}
  - {class: cabinet,        x: 7.7,  y: 1.9,  z: 0.0, width: 0.80, depth: 0.50, height: 1.00, yaw: 270}
  - {class: monitor_cart,   x: 5.4,  y: 0.6,  z: 0.0, width: 0.60, depth: 0.50, height: 1.50, yaw: 180}
  - {class: armchair,       x: 3.3,  y: 4.3,  z: 0.0, width: 0.75, depth: 0.75, height: 0.95, yaw: 30}
