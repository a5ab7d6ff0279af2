extends: ../default.yaml
description: default leaving a layer of carton products that carton seams cut into "cartons" as those boxes
classifier:
  params: {box_product_lattice: false}
