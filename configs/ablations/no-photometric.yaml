extends: ../default.yaml
description: default without lifting a dim intensity image (a 10/12-bit sensor in a 16-bit PNG) before the stages
photometric: {min_bright_level: 0.0}
