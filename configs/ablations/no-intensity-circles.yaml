extends: ../default.yaml
description: default without the intensity-circle search
classifier: {params: {intensity_circles: false}}
