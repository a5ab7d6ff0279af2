extends: ../default.yaml
description: default with intensity tops centred on their Hough centre (not refined in the image)
classifier:
  params: {intensity_refine_centres: false}
