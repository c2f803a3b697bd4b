# UQ St Lucia in the @utm_east@utm_north@ file-name layout of the VPR dataset downloaders;
# positives within 25 m.
data:
  format: utm
  root: data/st_lucia
  database: database
  queries: [queries]
  match: radius
  radius_m: 25.0
