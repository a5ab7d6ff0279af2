extends: ../default.yaml
description: default with 5 cm of floor around the load
work_area: {margin_m: 0.05}
