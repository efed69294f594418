# ToF crop/weed recognition (issue #8, docs/crop-weed.md): every threshold of `segment crop`,
# with the paper's values (Tables 2-3, Eqs. 2-8) where it gives them. Units: depth gradients in
# mm, amplitude gradients in 8-bit amplitude (intensity * 255 / amplitude_full_scale), API in
# [0, 1], N_C a count of neighbours within neighbour_radius_m. Keys marked "ours" in
# docs/crop-weed.md go beyond the paper; setting them to their "paper" value restores it:
# min_crop_height_m: 0, broccoli.min_plant_area_cm2: 0, broccoli.flood_into_core: true,
# track_frames: 0 (per-frame decisions only), greenbean.min_region_px: 10,
# greenbean.min_leaf_points: 20, greenbean.final_max_median_gi/gz: 0.
#   segment crop --in WORK --config configs/tof.yaml
segment:
  crop:
    amplitude_full_scale: 65535.0
    broccoli:
      dam_mm: 15.0
      dilation_iterations: 5
      dilation_min_api: 0.3
      expand_iterations: 2
      flood_into_core: false
      min_plant_area_cm2: 60.0
      min_plant_points: 100
      min_track_area_cm2: 150.0
      track_min_reappear: 0.5
      track_vote: 0.0
      min_region_points: 30
      min_region_px: 20
      opening_px: 3
      s1:
        max_gz: 150.0
        min_api: 0.65
        min_nc: 5
      s2:
        max_gi: 65.0
        max_gz: 220.0
        min_api: 0.6
        min_nc: 5
    broccoli_merge_m: 0.2
    curvature_min_neighbours: 4
    frame_height: 144
    frame_width: 176
    greenbean:
      boundary_iterations: 5
      boundary_max_dz_mm: 7.0
      boundary_max_gi: 70.0
      boundary_max_gz: 130.0
      expand_iterations: 5
      final_max_median_gi: 70.0
      final_max_median_gz: 45.0
      max_region_mean_gi: 25.0
      min_leaf_points: 1
      min_region_px: 1
      s1:
        max_curvature: 0.25
        max_gi: 25.0
        max_gz: 80.0
        min_api: 0.3
        min_nc: 7
      s2:
        max_curvature: 0.3
        max_gi: 35.0
        max_gz: 100.0
        min_api: 0.3
        min_nc: 5
      track_min_reappear: 0.9
      track_vote: 0.5
    greenbean_merge_m: 0.04
    max_depth_m: 1.5
    max_skipped_fraction: 0.5
    max_window_px: 7
    min_crop_height_m: 0.04
    min_detection_px: 30.0
    min_region_points: 4
    neighbour_radius_m: 0.01
    saturation_amplitude: 250.0
    skip_bad_frames: true
    track_frames: 3
    track_max_depth_m: 0.03
    track_min_overlap: 0.3
    weed_min_height_m: 0.03
    write_clouds: true
