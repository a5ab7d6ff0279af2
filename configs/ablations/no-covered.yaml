extends: ../default.yaml
description: default without rejecting faces that lie under surfaces above them
routes:
  box: {pose: {params: {max_covered_fraction: 1.0}}}
  product_top: {pose: {params: {max_covered_fraction: 1.0}}}
