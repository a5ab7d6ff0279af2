# Cylinders lying on their side on an EUR pallet: a steel drum, a stainless keg, a paper roll
# and a stretch-film roll (depal synth --layout configs/layouts/lying_cylinders.yaml).
name: lying cylinders - drum, keg, paper roll, film roll
seed: 11
camera: {sensor: structured_light, distance_m: 2.6}
pallet: eur
items:
  - {category: lying_cylinders, style: drum, position_m: [-0.3, 0.0], yaw_deg: 90.0, diameter_m: 0.58,
     length_m: 0.85}
  - {category: lying_cylinders, style: keg, position_m: [0.21, -0.12], yaw_deg: 91.0, diameter_m: 0.4,
     length_m: 0.55}
  - {category: lying_cylinders, style: paper_roll, position_m: [0.54, 0.0], yaw_deg: 90.0, diameter_m: 0.24,
     length_m: 0.7}
  - {category: lying_cylinders, style: film_roll, position_m: [0.21, 0.3], yaw_deg: -2.0, diameter_m: 0.16,
     length_m: 0.36}
