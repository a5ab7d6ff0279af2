extends: ../default.yaml
description: default with the lattice prior splitting whatever the film along its joints shows
routes: {product_top: {grouper: {params: {lattice_film_veto: false}}}}
