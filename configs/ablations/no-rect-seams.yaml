extends: ../default.yaml
description: default without seam splits of regions that pass as one rectangular product
classifier: {params: {product_seam_split_rect: false}}
