# The embedded procedural route world (`adapt synth --out data/synth`): frames ~1 m apart,
# sampled at the same arc-length positions in every traversal.
data:
  format: generic
  root: data/synth
  database: day
  queries: [day_offset, night]
  match: radius
  radius_m: 3.5
  window: 3
