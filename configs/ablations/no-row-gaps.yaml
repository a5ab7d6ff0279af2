extends: ../default.yaml
description: default without the row-gap split of packs standing side by side with a small gap
routes: {product_top: {grouper: {params: {row_gap_split: false}}}}
