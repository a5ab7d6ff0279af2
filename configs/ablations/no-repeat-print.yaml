extends: ../default.yaml
description: default without the repeated-print split
classifier: {params: {seam_repeat_min_ncc: 0.0}}
