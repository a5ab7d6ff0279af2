extends: ../default.yaml
description: default plus circle_dropouts
classifier: {params: {circle_dropouts: true}}
