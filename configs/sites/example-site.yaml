# Example customer site: the camera hangs higher (3.0-3.4 m to the item tops) over a cage with
# larger cartons and 1.5 l bottle packs. Only the overrides live here; `depal config diff
# configs/default.yaml configs/sites/example-site.yaml` prints what it changes.
extends: ../default.yaml
description: Example site - higher camera, large cartons, 1.5 l bottle packs.

classifier:
  params:
    box_min_area_m2: 0.02        # the smallest carton here is 0.16 x 0.14 m
routes:
  product_top:
    grouper:
      params:
        link_distance_m: 0.16    # 1.5 l bottles stand up to 0.1 m apart
cell:
  # camera 3.3 m above the pallet deck, looking straight down; pallet frame z up
  pallet_from_camera:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, -1.0, 0.0, 0.0]
    - [0.0, 0.0, -1.0, 3.3]
    - [0.0, 0.0, 0.0, 1.0]
  roi:
    x_m: [-0.7, 0.7]
    y_m: [-0.5, 0.5]
    z_m: [0.0, 2.2]
