extends: ../default.yaml
description: default without merging pieces of one product top (tops closer than 0.35 x the spacing)
routes: {product_top: {grouper: {params: {fragment_max_rel: 0.0}}}}
