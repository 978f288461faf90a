name: phone-cam
description: A 1280x720 phone camera held at chest height, tilted slightly down (as one photographs furniture and signs).
units: m
image_size: [1280, 720]
fx: 1000.0
fy: 1000.0
cx: 639.5
cy: 359.5
distortion: [0.03, -0.01, 0.0, 0.0, 0.0]
mount_height: 1.4
pitch: -5.0
