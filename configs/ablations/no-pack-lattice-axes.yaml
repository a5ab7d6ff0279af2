extends: ../default.yaml
description: default with packs' rectangles as the minimum-area rectangle of their centres again
routes:
  product_top: {pose: {params: {pack_lattice_axes: false}}}
