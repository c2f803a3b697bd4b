# 17-Places (indoor, day/night) in the VPR-Bench layout.
data:
  format: vprbench
  root: data/17places
  database: ref
  queries: [query]
  match: gt
  window: 3
