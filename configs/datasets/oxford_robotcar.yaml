# Oxford RobotCar: one folder per traversal with stereo/centre/<timestamp>.png and gps/ins.csv.
# Name the two traversals you downloaded, e.g. data.database=2014-12-09-13-21-02.
data:
  format: robotcar
  root: data/oxford_robotcar
  database: 2014-12-09-13-21-02
  queries: [2014-12-16-18-44-24]
  match: radius
  radius_m: 25.0
