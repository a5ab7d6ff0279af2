# Edge-based boundary detection (the paper's conventional baseline): the same segmentation, but
# every surface becomes one item fitted by a plane; no product-top classification, no surface
# graph. Floor and pallet deck are rejected by the same geometric support rule as the default.
description: >-
  Conventional baseline: every segmented surface is one item (plane RANSAC); no surface graph.
seed: 0

segmenter:
  plugin: watershed_edges
  params:
    alpha: 0.25
    min_region_area_m2: 0.00015

classifier:
  plugin: area_circle
  params:
    box_min_area_m2: 0.016

routes:
  box:         {kind: box, grouper: {plugin: single}, pose: {plugin: plane_ransac}}
  product_top: {kind: box, grouper: {plugin: single}, pose: {plugin: plane_ransac}}
  noise:       {kind: box, grouper: {plugin: single}, pose: {plugin: plane_ransac}}
  support: drop
