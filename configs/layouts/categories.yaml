# One item of every category, side by side on a pallet.
name: one of each category
seed: 9
camera: {sensor: structured_light, distance_m: 2.5}
pallet: eur
items:
  - {category: case, position_m: [-0.43, 0.24], size_m: [0.3, 0.2, 0.25]}
  - {category: box, position_m: [-0.12, 0.24], yaw_deg: 3.0, size_m: [0.28, 0.22, 0.3]}
  - {category: boxes, position_m: [0.3, 0.24], size_m: [0.25, 0.2, 0.22], grid: [2, 1], gap_m: 0.005}
  - {category: grains, position_m: [-0.3, -0.17], yaw_deg: -2.0, size_m: [0.55, 0.38, 0.14]}
  - {category: packs, position_m: [0.09, -0.02], grid: [2, 2], product_m: [0.095, 0.064, 0.167], gap_m: 0.001}
  - {category: paper_rolls, position_m: [0.12, -0.25], grid: [2, 2], diameter_m: 0.12, height_m: 0.105}
  - {category: cylinders, position_m: [0.42, -0.05], grid: [2, 3], diameter_m: 0.066, height_m: 0.168}
  - {category: bottles, position_m: [0.43, -0.28], grid: [3, 2], diameter_m: 0.07, height_m: 0.23,
     cap_diameter_m: 0.03}
