extends: ../default.yaml
description: default with packs of any size offered (packs pressed together into one are offered as one)
routes: {product_top: {pose: {params: {max_pack_side_m: 0.0, max_pack_products: 0}}}}
