# Greenhouse preset: turntable RGB-D scans of potted sorghum. Keys as in field.yaml.
reconstruct:
  colmap:
    binary: colmap
segment:
  # Stem/leaf segmentation (docs/segment.md). The model's feature layout must match features.*.
  model: models/greenhouse.model
  features:
    k_normals: 15
    k_fpfh: 125
    global: whole
  crf:
    iterations: 5
phenotype:
  # Greenhouse turntable clouds: thinner stems, dense fused RGB-D points.
  stem:
    radius_min_m: 0.002
    radius_max_m: 0.02
    ransac_iterations: 2000
    axis_prior_deg: 30
    segment_length_m: 0.08
  nodes:
    radius_expansion: 0.25
    min_shell_m: 0.005
  leaves:
    normal_angle_deg: 30
    curvature_max: 0.1
simulate:
  # Young potted sorghum on a turntable; `simulate --preset greenhouse` starts from this section.
  plant:
    base_diameter_m: {min: 0.010, max: 0.018}
    node_count: {min: 6, max: 9}
    first_internode_m: {min: 0.03, max: 0.05}
    internode_growth: {min: 1.03, max: 1.10}
    insertion_angle_deg: {min: 15, max: 60}
    leaf_length_m: {min: 0.2, max: 0.55}
    leaf_max_width_m: {min: 0.03, max: 0.06}
    droop_deg: {min: 20, max: 70}
    tiller_probability: 0.1
  pod:
    neighbour_plants_per_row: 0
