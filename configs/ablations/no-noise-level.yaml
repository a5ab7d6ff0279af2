extends: ../default.yaml
description: default without judging small regions' tilt against the sensor's noise (noisy lids stay noise)
classifier: {params: {product_slope_noise_k: 0.0}}
