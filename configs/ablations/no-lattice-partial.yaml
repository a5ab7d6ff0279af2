extends: ../default.yaml
description: default with the lattice prior leaving whole every pack whose lattice has empty sites
routes: {product_top: {grouper: {params: {lattice_partial: false}}}}
