extends: ../default.yaml
description: default without cutting packs along film valleys (packs pressed together aligned stay merged)
routes: {product_top: {grouper: {params: {film_valley_split: false}}}}
