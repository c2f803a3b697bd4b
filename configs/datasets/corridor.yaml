# Corridor (Milford 2013) in the VPR-Bench layout: query/ ref/ ground_truth_new.npy (+-2 frames).
data:
  format: vprbench
  root: data/corridor
  database: ref
  queries: [query]
  match: gt
  window: 2
  image_size: [112, 112]
