extends: ../default.yaml
description: default without the wider dropout bridging over dark pixels
segmenter: {params: {dark_bridge_window_m: 0.0}}
