extends: ../default.yaml
description: default with the row-gap split's significance back at 4 standard errors (the plugin default)
routes:
  product_top:
    grouper:
      params: {row_gap_z: 4.0}
