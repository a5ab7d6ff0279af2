extends: ../default.yaml
description: default without splitting box-sized regions made of equal touching discs
classifier: {params: {touching_discs: false}}
