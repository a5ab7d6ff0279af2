extends: ../default.yaml
description: default without the intensity search's small-radius band (circles under 7 px, session 20)
classifier:
  params: {intensity_small_min_agreement: 1.5}
