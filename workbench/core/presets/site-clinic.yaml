name: clinic
description: >
  A 30 m x 14 m clinic floor: a reception area at the west end and a 2.4 m corridor east from it,
  with four two-bed wards, a treatment room, a staff room and a day room off it. 35 landmarks of 11
  classes, most of them look-alikes: an exit sign over every door (and over the main entrance and
  the corridor's east end), a hand sanitizer beside every door, four fire extinguishers along the
  corridor and eight identical beds; a reception desk, a clock, a vending machine, a sofa, an exam
  table, a medicine cabinet and a fridge are one of a kind. Interior walls are 0.12 m thick; signs,
  sanitizers and extinguishers hang flush on the corridor faces (0.06 m off the centre lines).
units: m
floor:
  width: 30.0
  depth: 14.0
  wall_height: 2.8
walls:
  # the corridor's walls, y = 5.8 and 8.2; openings are metres from x = 6 (ward and treatment doors
  # 1.2 m wide for beds, the staff room's 1.0 m), 2.1 m high
  - points: [[6, 5.8], [30, 5.8]]
    thickness: 0.12
    openings:
      - {start: 2.4, end: 3.6}     # ward-1, x 8.4..9.6
      - {start: 8.4, end: 9.6}     # ward-2, x 14.4..15.6
      - {start: 14.4, end: 15.6}   # treatment, x 20.4..21.6
      - {start: 20.5, end: 21.5}   # staff, x 26.5..27.5
  - points: [[6, 8.2], [30, 8.2]]
    thickness: 0.12
    openings:
      - {start: 2.4, end: 3.6}     # ward-3, x 8.4..9.6
      - {start: 8.4, end: 9.6}     # ward-4, x 14.4..15.6
      - {start: 17.4, end: 18.6}   # day-room, x 23.4..24.6
  # reception's east walls (the corridor opens into reception between them)
  - {points: [[6, 0], [6, 5.8]], thickness: 0.12}
  - {points: [[6, 8.2], [6, 14]], thickness: 0.12}
  # partitions between the rooms
  - {points: [[12, 0], [12, 5.8]], thickness: 0.12}
  - {points: [[18, 0], [18, 5.8]], thickness: 0.12}
  - {points: [[24, 0], [24, 5.8]], thickness: 0.12}
  - {points: [[12, 8.2], [12, 14]], thickness: 0.12}
  - {points: [[18, 8.2], [18, 14]], thickness: 0.12}
rooms:  # on the walls' centre lines, so that the rooms tile the floor
  - {name: reception, polygon: [[0, 0], [6, 0], [6, 14], [0, 14]]}
  - {name: corridor, polygon: [[6, 5.8], [30, 5.8], [30, 8.2], [6, 8.2]]}
  - {name: ward-1, polygon: [[6, 0], [12, 0], [12, 5.8], [6, 5.8]]}
  - {name: ward-2, polygon: [[12, 0], [18, 0], [18, 5.8], [12, 5.8]]}
  - {name: treatment, polygon: [[18, 0], [24, 0], [24, 5.8], [18, 5.8]]}
  - {name: staff, polygon: [[24, 0], [30, 0], [30, 5.8], [24, 5.8]]}
  - {name: ward-3, polygon: [[6, 8.2], [12, 8.2], [12, 14], [6, 14]]}
  - {name: ward-4, polygon: [[12, 8.2], [18, 8.2], [18, 14], [12, 14]]}
  - {name: day-room, polygon: [[18, 8.2], [30, 8.2], [30, 14], [18, 14]]}
landmarks:
  # exit signs over the doors, on the corridor faces (y 5.86 and 8.14), facing the corridor
  - {class: exit_sign, id: exit-ward-1,    x: 9.0,   y: 5.88, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 180, mount: wall}
  - {class: exit_sign, id: exit-ward-2,    x: 15.0,  y: 5.88, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 180, mount: wall}
  - {class: exit_sign, id: exit-treatment, x: 21.0,  y: 5.88, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 180, mount: wall}
  - {class: exit_sign, id: exit-staff,     x: 27.0,  y: 5.88, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 180, mount: wall}
  - {class: exit_sign, id: exit-ward-3,    x: 9.0,   y: 8.12, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 0,   mount: wall}
  - {class: exit_sign, id: exit-ward-4,    x: 15.0,  y: 8.12, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 0,   mount: wall}
  - {class: exit_sign, id: exit-day-room,  x: 24.0,  y: 8.12, z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 0,   mount: wall}
  # over the main entrance (west wall) and at the corridor's east end
  - {class: exit_sign, id: exit-main,      x: 0.02,  y: 7.0,  z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 90,  mount: wall}
  - {class: exit_sign, id: exit-east,      x: 29.98, y: 7.0,  z: 2.2, width: 0.40, depth: 0.04, height: 0.20, yaw: 270, mount: wall}
  # a hand sanitizer 0.3 m past each door's east jamb, on the corridor face
  - {class: hand_sanitizer, id: sanitizer-ward-1,    x: 9.9,  y: 5.88, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 180, mount: wall}
  - {class: hand_sanitizer, id: sanitizer-ward-2,    x: 15.9, y: 5.88, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 180, mount: wall}
  - {class: hand_sanitizer, id: sanitizer-treatment, x: 21.9, y: 5.88, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 180, mount: wall}
  - {class: hand_sanitizer, id: sanitizer-staff,     x: 27.8, y: 5.88, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 180, mount: wall}
  - {class: hand_sanitizer, id: sanitizer-ward-3,    x: 9.9,  y: 8.12, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 0,   mount: wall}
  - {class: hand_sanitizer, id: sanitizer-ward-4,    x: 15.9, y: 8.12, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 0,   mount: wall}
  - {class: hand_sanitizer, id: sanitizer-day-room,  x: 24.9, y: 8.12, z: 1.1, width: 0.15, depth: 0.04, height: 0.30, yaw: 0,   mount: wall}
  # fire extinguishers on brackets along the corridor, alternating sides (0.16 deep: centre 0.14 off)
  - {class: fire_extinguisher, id: extinguisher-1, x: 12.5, y: 5.94, z: 0.4, width: 0.20, depth: 0.16, height: 0.60, yaw: 180, mount: wall}
  - {class: fire_extinguisher, id: extinguisher-2, x: 18.5, y: 8.06, z: 0.4, width: 0.20, depth: 0.16, height: 0.60, yaw: 0,   mount: wall}
  - {class: fire_extinguisher, id: extinguisher-3, x: 24.5, y: 5.94, z: 0.4, width: 0.20, depth: 0.16, height: 0.60, yaw: 180, mount: wall}
  - {class: fire_extinguisher, id: extinguisher-4, x: 28.5, y: 8.06, z: 0.4, width: 0.20, depth: 0.16, height: 0.60, yaw: 0,   mount: wall}
  # two beds a ward, heads to the outer wall
  - {class: bed, id: ward-1-bed-1, x: 7.5,  y: 1.05,  z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 90}
  - {class: bed, id: ward-1-bed-2, x: 10.5, y: 1.05,  z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 90}
  - {class: bed, id: ward-2-bed-1, x: 13.5, y: 1.05,  z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 90}
  - {class: bed, id: ward-2-bed-2, x: 16.5, y: 1.05,  z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 90}
  - {class: bed, id: ward-3-bed-1, x: 7.5,  y: 12.95, z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 270}
  - {class: bed, id: ward-3-bed-2, x: 10.5, y: 12.95, z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 270}
  - {class: bed, id: ward-4-bed-1, x: 13.5, y: 12.95, z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 270}
  - {class: bed, id: ward-4-bed-2, x: 16.5, y: 12.95, z: 0, width: 2.00, depth: 0.90, height: 0.60, yaw: 270}
  # one of a kind
  - {class: reception_desk,   x: 2.5,   y: 10.8,  z: 0,   width: 2.40, depth: 0.80, height: 1.10, yaw: 0}
  - {class: clock,            x: 3.0,   y: 13.98, z: 1.9, width: 0.35, depth: 0.04, height: 0.35, yaw: 0,   mount: wall}
  - {class: vending_machine,  x: 28.5,  y: 13.55, z: 0,   width: 0.90, depth: 0.80, height: 1.85, yaw: 0}
  - {class: sofa,             x: 22.0,  y: 13.5,  z: 0,   width: 2.00, depth: 0.90, height: 0.85, yaw: 0}
  - {class: exam_table,       x: 21.0,  y: 2.5,   z: 0,   width: 1.90, depth: 0.70, height: 0.80, yaw: 90}
  - {class: medicine_cabinet, x: 19.5,  y: 0.25,  z: 0,   width: 1.00, depth: 0.45, height: 1.90, yaw: 180}
  - {class: fridge,           x: 29.65, y: 1.0,   z: 0,   width: 0.60, depth: 0.60, height: 1.80, yaw: 270}
