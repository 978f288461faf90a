name: lab-room
description: >
  A 161 in x 169 in room with seven furniture landmarks, after the room of our reference thesis.
units: in
floor:
  width: 161
  depth: 169
  wall_height: 96
landmarks:
  - {class: desk_chair,   x: 30,  y: 140, z: 0, width: 24, depth: 24, height: 38, yaw: 0}
  - {class: shelf,        x: 150, y: 120, z: 0, width: 36, depth: 14, height: 72, yaw: 270}
  - {class: mini_fridge,  x: 140, y: 20,  z: 0, width: 19, depth: 20, height: 33, yaw: 180}
  - {class: small_table,  x: 80,  y: 150, z: 0, width: 24, depth: 24, height: 26, yaw: 0}
  - {class: coffee_table, x: 80,  y: 80,  z: 0, width: 40, depth: 22, height: 17, yaw: 0}
  - {class: sofa,         x: 18,  y: 70,  z: 0, width: 72, depth: 34, height: 33, yaw: 90}
  - {class: armchair,     x: 120, y: 150, z: 0, width: 32, depth: 32, height: 36, yaw: 0}
