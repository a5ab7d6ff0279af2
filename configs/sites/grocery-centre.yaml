# Grocery centre: mixed cartons, cases and sacks of flour/sugar, few shrink packs. Sacks bulge,
# so the plane fitter accepts a wider band for soft tops; small cartons (0.12 x 0.1 m) exist,
# so the box area threshold is lower.
extends: ../default.yaml
description: Grocery centre - mixed cartons, cases and sacks.

classifier:
  params:
    box_min_area_m2: 0.011
routes:
  box:
    pose:
      params:
        curved_band_m: 0.06
