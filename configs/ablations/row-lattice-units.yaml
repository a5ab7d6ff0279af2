extends: ../default.yaml
description: default letting a single row of products be the lattice unit that splits other packs
routes:
  product_top:
    grouper:
      params: {lattice_min_side: 1}
