extends: ../default.yaml
description: default plus seam splits only into parts of alike mean intensity (off by default)
classifier: {params: {seam_max_part_difference: 0.2}}
