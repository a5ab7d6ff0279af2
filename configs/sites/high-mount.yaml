# A cell whose camera hangs 3.6 m above the floor (item tops 2.9-3.4 m away) over a cage
# trolley: the cage base is 0.2 m high, and the cage's side mesh lies outside the ROI.
extends: ../default.yaml
description: High camera mount over a cage trolley.

classifier:
  params:
    support_level_span_m: 0.25
cell:
  pallet_from_camera:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, -1.0, 0.0, 0.0]
    - [0.0, 0.0, -1.0, 3.6]
    - [0.0, 0.0, 0.0, 1.0]
  roi:
    x_m: [-0.55, 0.55]
    y_m: [-0.4, 0.4]
    z_m: [0.2, 2.2]
