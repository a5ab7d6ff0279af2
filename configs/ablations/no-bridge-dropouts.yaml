extends: ../default.yaml
description: default without bridging a box face's dropouts before the border trimming of plane_ransac
routes: {box: {pose: {params: {bridge_dropouts: false}}}}
