# Oxford RobotCar: one folder per traversal with stereo/centre/<timestamp>.png and gps/ins.csv.
# Name the two traversals you downloaded, e.g. data.database=2014-12-09-13-21-02.
data:
  format: robotcar
  root: data/oxford_robotcar
  database: 2014-12-09-13-21-02
  queries: [2014-12-16-18-44-24]
  match: radius
  radius_m: 25.0
# The stereo centre camera runs at 16 Hz: DoRA's clips take frames 2 s apart (60 frames of its
# 30 fps video), so clip frames are spaced in seconds here (about 32 frames), where a stride of
# one frame would make an 8-frame clip of 0.44 s.
video:
  clip_stride_s: 2.0
