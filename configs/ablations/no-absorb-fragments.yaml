extends: ../default.yaml
description: default where intensity circles do not take in the pieces of a top found in depth
classifier:
  params: {intensity_absorb_fragments: false}
