extends: ../default.yaml
description: default without relinking a layer after setting aside tops left alone between products
routes: {product_top: {grouper: {params: {drop_interlopers: false}}}}
