extends: ../default.yaml
description: default without moving noisy top centres onto their layer plane
routes: {product_top: {grouper: {params: {centres_on_plane: false}}}}
