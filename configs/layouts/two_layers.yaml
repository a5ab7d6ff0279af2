# Two layers: a carton resting across two lower ones hides part of their tops (occluded: true).
name: two layers with partly hidden cartons
seed: 4
camera: {sensor: structured_light, distance_m: 2.6}
pallet: eur
items:
  - {category: box, position_m: [-0.3, 0.0], size_m: [0.5, 0.35, 0.25]}
  - {category: box, position_m: [0.26, 0.0], size_m: [0.5, 0.35, 0.25]}
  - {category: cylinders, position_m: [0.0, -0.3], grid: [6, 2], diameter_m: 0.066, height_m: 0.115}
  # upper layer: rests on both cartons above
  - {category: box, position_m: [-0.02, 0.05], yaw_deg: 5.0, size_m: [0.4, 0.3, 0.2]}
