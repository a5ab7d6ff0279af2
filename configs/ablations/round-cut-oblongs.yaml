extends: ../default.yaml
description: default cutting an oblong carton-product top down to the circle that fits one of its ends
classifier:
  params: {circle_min_region_share: 0.0}
