extends: ../default.yaml
description: default without dropping items that share another item's top face
duplicates: {enabled: false}
