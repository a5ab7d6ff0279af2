extends: ../default.yaml
description: default splitting a carton at a lone seam along the middle of its longer side (its own flap seam)
classifier:
  params: {seam_flap_check: false}
