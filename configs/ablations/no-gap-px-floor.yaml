extends: ../default.yaml
description: default with the row-gap floor in metres only (no floor of 2 pixels at the pack's depth)
routes:
  product_top:
    grouper:
      params: {row_gap_min_px: 0.0}
