extends: ../default.yaml
description: default with neighbour-only depth steps (no long-span steps on noisy captures)
segmenter: {params: {step_span_px: 1}}
