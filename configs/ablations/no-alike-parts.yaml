extends: ../default.yaml
description: default letting a seam split cut a carton into parts of any mean intensity (the plugin default)
classifier: {params: {seam_max_part_difference: 1.0}}
