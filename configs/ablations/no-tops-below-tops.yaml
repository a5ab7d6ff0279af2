extends: ../default.yaml
description: default keeping product tops whose circle encloses a higher product top (shoulder rings)
classifier:
  params: {drop_tops_below_tops: false}
