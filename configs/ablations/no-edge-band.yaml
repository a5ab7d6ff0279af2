extends: ../default.yaml
description: default without the rim-band test of intensity circles (disc against the wide ring only)
classifier:
  params: {intensity_edge_band: false}
