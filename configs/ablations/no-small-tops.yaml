extends: ../default.yaml
description: default keeping tops much smaller than all their nearest tops (film between products)
routes:
  product_top:
    grouper:
      params: {min_area_rel: 0.0}
