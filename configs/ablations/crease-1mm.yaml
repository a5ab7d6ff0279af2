extends: ../default.yaml
description: default with the curvature certainty floor back at 1 mm (the plugin default)
segmenter:
  params: {crease_depth_m: 0.001}
