extends: ../default.yaml
description: default with the paper's nearest-neighbour rule and one median per component
routes: {product_top: {grouper: {params: {neighbour_rule: nearest, median_by_direction: false}}}}
