name: lab-room
description: >
  A 161 in x 169 in room with seven furniture landmarks, after the room of our reference thesis.
  Every piece stands against a wall and faces the free middle of the room, so that each can be
  photographed squarely from 40 to 100 in (the thesis's calibration distances) and seen whole from
  across the room by a camera at table or chest height.
units: in
floor:
  width: 161
  depth: 169
  wall_height: 96
landmarks:
  - {class: desk_chair,   x: 14,  y: 135, z: 0, width: 24, depth: 24, height: 38, yaw: 90}
  - {class: shelf,        x: 40,  y: 161, z: 0, width: 36, depth: 14, height: 72, yaw: 0}
  - {class: mini_fridge,  x: 150, y: 45,  z: 0, width: 19, depth: 20, height: 33, yaw: 270}
  - {class: small_table,  x: 120, y: 156, z: 0, width: 24, depth: 24, height: 26, yaw: 0}
  - {class: coffee_table, x: 149, y: 110, z: 0, width: 40, depth: 22, height: 17, yaw: 270}
  - {class: sofa,         x: 80,  y: 18,  z: 0, width: 72, depth: 34, height: 33, yaw: 180}
  - {class: armchair,     x: 17,  y: 85,  z: 0, width: 32, depth: 32, height: 36, yaw: 90}
