# UQ St Lucia in the @utm_east@utm_north@ file-name layout of the VPR dataset downloaders;
# positives within 25 m.
data:
  format: utm
  root: data/st_lucia
  database: database
  queries: [queries]
  match: radius
  radius_m: 25.0
# DoRA's clips take frames 2 s apart. The downloaders sample St Lucia by distance (a frame every
# 5 m, none while the car stands) and leave the timestamp empty or at one-second resolution, so
# clip frames are spaced in metres: 15 m is about 2 s at 27 km/h (3 frames of the 5 m sampling).
video:
  clip_stride_m: 15.0
