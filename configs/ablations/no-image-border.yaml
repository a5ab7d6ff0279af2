extends: ../default.yaml
description: default offering items whose top face reaches the image border (only partly seen)
image_border: {enabled: false}
