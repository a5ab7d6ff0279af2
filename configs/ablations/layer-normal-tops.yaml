extends: ../default.yaml
description: default judging each layer plane against its tops' own normals (the paper), not the scene's up
routes: {product_top: {grouper: {params: {layer_normal: tops}}}}
