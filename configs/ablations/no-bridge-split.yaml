extends: ../default.yaml
description: default without cuts at single shifted or lengthened edges between two parts of a pack
routes: {product_top: {grouper: {params: {bridge_split: false}}}}
