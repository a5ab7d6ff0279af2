extends: ../default.yaml
description: default with the lattice prior leaving whole every pack whose lattice another pack shows
routes: {product_top: {grouper: {params: {lattice_outnumbered: false}}}}
