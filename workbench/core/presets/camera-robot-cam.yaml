name: robot-cam
description: A 640x480 robot camera with a ~63 degree horizontal field of view and mild barrel distortion.
units: m
image_size: [640, 480]
fx: 525.0
fy: 525.0
cx: 319.5
cy: 239.5
distortion: [-0.02, 0.005, 0.0, 0.0, 0.0]
mount_height: 1.2
pitch: 0.0
