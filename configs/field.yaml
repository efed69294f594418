# Field preset: sensor-pod scans of sorghum in the field. Every key is optional; a missing key
# keeps its built-in default, and `<tool> --help` lists all keys with their defaults.
reconstruct:
  colmap:
    binary: colmap
segment:
  # Stem/leaf segmentation (docs/segment.md). The model's feature layout must match features.*.
  model: models/field.model
  features:
    k_normals: 15
    k_fpfh: 125
    global: whole
  crf:
    iterations: 5
phenotype:
  # Field pod clouds (MVS): thick, bent stems up to 2.8 cm; both radius limits must be set.
  stem:
    radius_min_m: 0.002
    radius_max_m: 0.03
    ransac_iterations: 2000
    axis_prior_deg: 30
    segment_length_m: 0.08
  nodes:
    radius_expansion: 0.25
    min_shell_m: 0.005
  leaves:
    normal_angle_deg: 30
    curvature_max: 0.1
  # `phenotype stem-width` (docs/stem-width.md): sorghum. The paper's tuning was 25x3 / 15x15 and
  # 40 deg; its 25 px dilation erases stems under ~13 mm at 30 cm (plot means read high) and 40
  # deg lets hanging leaves through, so these are the defaults chosen on the simulated plots.
  stem_width:
    camera: side
    window: {x: 0, width: 192}
    dilate: {width: 15, height: 3}
    erode: {size: 9}
    components: {min_area_px: 3000, min_eccentricity: 0.8, max_tilt_deg: 28}
    lines: 8
    # Leaves at the row's depth: dropped when the LIDAR sees no stem where the track is, or only
    # a neighbour's edge off to one side (max_lidar_offset, a fraction of the half width), or when
    # the track leans like a leaf. camera_above_m is the rig's camera-to-LIDAR-plane height.
    # stem_depth: each stem's LIDAR width at its own depth (its returns), not the row line's.
    # distinct_spacing_m keeps two stems nearer than min_spacing_m when that far apart, each centred
    # on its own LIDAR returns and seen in comparable frames (distinct_min_frame_ratio; round 7).
    track: {max_lidar_gap_m: 0.012, max_lean: 0.13, max_lidar_offset: 0.7, min_spacing_m: 0.025,
            distinct_spacing_m: 0.02, distinct_lidar_offset: 0.2,
            distinct_min_frame_ratio: 0.5}
    lidar: {camera_above_m: 0.2, camera_ahead_m: 0, stem_depth: true}
simulate:
  # Field sorghum at mid-season; `simulate --preset field` starts from this section.
  plant:
    base_diameter_m: {min: 0.012, max: 0.028}
    node_count: {min: 6, max: 14}
    first_internode_m: {min: 0.04, max: 0.09}
    internode_growth: {min: 1.04, max: 1.14}
    insertion_angle_deg: {min: 15, max: 70}
    leaf_length_m: {min: 0.2, max: 1.0}
    leaf_max_width_m: {min: 0.03, max: 0.10}
    droop_deg: {min: 20, max: 100}
    tiller_probability: 0.3
  pod:
    image_width: 1280
    image_height: 960
    plant_distance_m: {min: 0.2, max: 0.5}
    neighbour_plants_per_row: 3
