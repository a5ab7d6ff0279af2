extends: ../default.yaml
description: default with the stages seeing the whole view, the bare floor around the load included (no work-area crop)
work_area: {enabled: false}
