extends: ../default.yaml
description: default offering items that lie, as the camera sees them, under the face of an item above them
duplicates: {drop_hidden: false}
