%YAML:1.0
---
# The synthetic capture's camera (probelit.synth.default_camera): a typical 640x480 webcam,
# 60 degrees horizontal FOV, principal point slightly off centre, no distortion.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 554.26, 0., 323.7, 0., 554.26, 236.4, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
