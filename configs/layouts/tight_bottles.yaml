# The paper's failure case: two identical bottle packs touching exactly aligned, so the product
# spacing continues across the boundary (ground truth marks both as category bottles_tight).
name: two bottle packs touching, aligned
seed: 3
camera: {sensor: structured_light, distance_m: 2.7, tilt_deg: [0.5, 0.8]}
pallet: eur
items:
  - {category: bottles, position_m: [-0.15, 0.0], grid: [4, 3], diameter_m: 0.075, height_m: 0.25,
     cap_diameter_m: 0.028, appearance_seed: 5}
  - {category: bottles, position_m: [0.15, 0.0], grid: [4, 3], diameter_m: 0.075, height_m: 0.25,
     cap_diameter_m: 0.028, appearance_seed: 5}
  - {category: box, position_m: [0.0, 0.28], size_m: [0.5, 0.2, 0.18]}
