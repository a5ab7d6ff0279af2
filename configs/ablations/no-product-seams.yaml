extends: ../default.yaml
description: default without product seam splits
classifier: {params: {product_seam_split: false}}
