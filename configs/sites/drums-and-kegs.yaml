# A site that also ships kegs, drums and big paper / film rolls lying on their side. Their
# mantles are box-sized but curved: area_circle labels them `curved` when the region's normals
# turn by more than curved_min_deg further across than along it (lying cylinders seen from above
# 47-80 deg on the `lying` mix, domed sacks up to 26, flat tops ~0 on table1 scenes) and a
# cylinder fit gives the top line's pose and the diameter. Everything else follows the default.
extends: ../default.yaml
description: Default method plus lying cylinders (kegs, drums, big rolls) fitted as cylinders.

classifier:
  params:
    curved_min_deg: 35.0
routes:
  curved:
    kind: box
    grouper: {plugin: single}
    pose:
      plugin: cylinder_ransac
      params:
        min_radius_m: 0.05       # the thinnest roll here is 0.2 m across
        max_radius_m: 0.5        # drums are 0.56-0.6 m across
