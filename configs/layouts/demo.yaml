# depal demo scene: mixed cartons plus two bottle packs side by side with a ~20 mm gap.
# Pallet frame: origin on the floor below the pallet centre, +z up, +x along the 1.2 m side.
name: demo - mixed cartons and two bottle packs 20 mm apart
seed: 7
camera: {sensor: structured_light, distance_m: 2.8, target_m: [0.0, 0.0], tilt_deg: [1.0, -0.5], yaw_deg: 0.0}
pallet: eur
items:
  - {category: box, position_m: [-0.4, 0.2], yaw_deg: 2.0, size_m: [0.4, 0.3, 0.3]}
  - {category: box, position_m: [-0.4, -0.2], yaw_deg: -1.5, size_m: [0.35, 0.28, 0.22]}
  - {category: case, position_m: [-0.02, 0.25], size_m: [0.3, 0.2, 0.2]}
  - {category: boxes, position_m: [-0.02, -0.2], yaw_deg: 0.5, size_m: [0.2, 0.18, 0.25], grid: [1, 2], gap_m: 0.004}
  # two identical 3x2 packs of 80 mm bottles, 20 mm apart along y
  - {category: bottles, position_m: [0.42, 0.1], grid: [3, 2], diameter_m: 0.08, height_m: 0.27,
     cap_diameter_m: 0.03, gap_m: 0.001, appearance_seed: 11}
  - {category: bottles, position_m: [0.42, -0.081], yaw_deg: 0.8, grid: [3, 2], diameter_m: 0.08, height_m: 0.27,
     cap_diameter_m: 0.03, gap_m: 0.001, appearance_seed: 11}
