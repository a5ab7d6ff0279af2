extends: ../default.yaml
description: default with the support span sweeping every region in it, product tops too (the rule before session 20)
classifier:
  params: {support_span_spares_tops: false}
