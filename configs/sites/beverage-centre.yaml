# Beverage distribution centre: mostly shrink-wrapped PET bottle and can packs (6 x 1.5 l, 24 x
# 0.33 l), few cartons. Packs are often stacked tight, so the surface graph cuts at a tighter
# spacing tolerance; packs of fewer than 4 linked tops are never offered (every pack has >= 6).
extends: ../default.yaml
description: Beverage centre - bottle and can packs, tight stacking.

routes:
  product_top:
    grouper:
      params:
        tolerance_rel: 0.04
        min_pack_products: 4
cell:
  pallet_from_camera:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, -1.0, 0.0, 0.0]
    - [0.0, 0.0, -1.0, 2.9]
    - [0.0, 0.0, 0.0, 1.0]
  roi:
    x_m: [-0.65, 0.65]
    y_m: [-0.45, 0.45]
    z_m: [0.15, 2.0]
