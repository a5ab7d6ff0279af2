extends: ../default.yaml
description: default with every film-valley cut kept (also one that halves a pack size two other packs show)
routes: {product_top: {grouper: {params: {film_cut_lattice_veto: false}}}}
