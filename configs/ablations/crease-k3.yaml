extends: ../default.yaml
description: default with the curvature certainty scale at 3 robust sigmas (before 2026-12-13)
segmenter: {params: {crease_noise_k: 3.0}}
