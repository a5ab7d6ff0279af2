extends: ../default.yaml
description: default leaving a pack's carton products segmented together as one box
classifier:
  params: {box_product_split: false}
