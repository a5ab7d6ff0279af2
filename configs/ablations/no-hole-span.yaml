extends: ../default.yaml
description: default bridging small dropout holes whatever depths surround them
segmenter: {params: {hole_max_span_steps: 0.0, hole_span_m: 0.0}}
