extends: ../default.yaml
description: default letting a layer plane tilt against its tops' own normals up to 20 deg (two heights in one layer)
routes: {product_top: {grouper: {params: {layer_tilt_se_k: 0.0}}}}
