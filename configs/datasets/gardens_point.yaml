# QUT Gardens Point Walking. The paper's pair is night_right against day_left; the copy in
# ../shared/data holds day_left/day_right only: add data.queries=day_right.
data:
  format: gardens_point
  root: data/gardens_point_walking
  database: day_left
  queries: [night_right]
  match: index
  window: 3
