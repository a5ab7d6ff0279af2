extends: ../default.yaml
description: default without the lattice prior (packs whose lattice is a multiple of another pack's)
routes: {product_top: {grouper: {params: {lattice_prior: false}}}}
