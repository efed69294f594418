include(GoogleTest)

# A GoogleTest executable registered with CTest, one CTest case per TEST.
function(phenopod_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPENDS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPENDS} GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  phenopod_target_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "PHENOPOD_SOURCE_DIR=${CMAKE_SOURCE_DIR}")
endfunction()

phenopod_add_test(core_tests
  SOURCES
    unit/atomic_file_test.cc
    unit/config_test.cc
    unit/json_io_test.cc
    unit/pcd_test.cc
    unit/ply_test.cc
    unit/scan_test.cc
    unit/stage_test.cc
  DEPENDS phenopod_core phenopod::pcl)

# The PCL boundary under AddressSanitizer: our code built with our flags (C++17,
# EIGEN_HAS_CXX17_OVERALIGN=0) and ASan, against Debian's PCL built without it. A mismatch in
# Eigen's aligned new/delete shows up as an alloc-dealloc mismatch or a bad free.
add_executable(pcl_boundary_asan_test unit/pcl_boundary_test.cc)
target_link_libraries(pcl_boundary_asan_test PRIVATE phenopod::pcl GTest::gtest GTest::gtest_main)
target_compile_options(pcl_boundary_asan_test PRIVATE -fsanitize=address -fno-omit-frame-pointer)
target_link_options(pcl_boundary_asan_test PRIVATE -fsanitize=address)
# Under ASan, Eigen stops assuming malloc is 16-byte aligned and switches to its offsetting
# handmade_aligned_malloc, while Debian's PCL (built without ASan) frees with plain free():
# a bad free inside RandomSampleConsensus. Pin the setting PCL was built with. Any sanitized
# target that links PCL needs the same.
target_compile_definitions(pcl_boundary_asan_test PRIVATE EIGEN_MALLOC_ALREADY_ALIGNED=1)
phenopod_target_warnings(pcl_boundary_asan_test)
add_test(NAME pcl_boundary_asan COMMAND pcl_boundary_asan_test)
set_tests_properties(pcl_boundary_asan PROPERTIES
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0:alloc_dealloc_mismatch=1:abort_on_error=0")

# Each executable's --help, a usage error and bad input data, with their exit codes.
add_test(NAME cli_exit_codes
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/exit_codes.sh ${CMAKE_BINARY_DIR}/bin)

phenopod_add_test(simulate_tests
  SOURCES
    unit/render_test.cc
    unit/plant_test.cc
    unit/simulate_scan_test.cc
  DEPENDS phenopod_simulate)

phenopod_add_test(reconstruct_tests
  SOURCES
    unit/colmap_model_test.cc
    unit/metric_alignment_test.cc
    unit/patch_match_test.cc
    unit/reconstruct_evaluate_test.cc
    unit/turntable_test.cc
  DEPENDS phenopod_reconstruct phenopod_simulate)

add_test(NAME sample_turntable_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/sample_turntable.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})

# Campaign runner (scripts/phenopod run, Snakemake 7): reruns, failures.csv, SIGKILL, --dry-run.
add_test(NAME workflow_campaign
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/workflow/campaign.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(workflow_campaign PROPERTIES LABELS workflow TIMEOUT 900)

# The Slurm profile on a one-node Slurm cluster on localhost (root; installs slurm-wlm and munge
# when missing); matches a local run. Skipped (exit 77) where Slurm cannot be started.
add_test(NAME workflow_slurm
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/workflow/slurm.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(workflow_slurm PROPERTIES LABELS slurm TIMEOUT 600 SKIP_RETURN_CODE 77)

# Campaign report (scripts/workflow/report.py) in headless Chromium; exit 77 = skipped (no chromium).
add_test(NAME workflow_report
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/workflow/report.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(workflow_report PROPERTIES LABELS workflow TIMEOUT 180 SKIP_RETURN_CODE 77)

# segment: FPFH against PCL, KDE mode, dense CRF against brute force, SVM against libsvm.
phenopod_add_test(segment_tests
  SOURCES
    unit/segment_features_test.cc
    unit/segment_global_test.cc
    unit/segment_crf_test.cc
    unit/segment_svm_test.cc
  DEPENDS phenopod::libsvm phenopod_segment phenopod::pcl)  # libsvm first: see segment/CMakeLists.txt

# segment on the sample turntable reconstruction: bounded accuracy, rerun skip, bad input.
add_test(NAME segment_sample_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/segment_sample.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(segment_sample_end_to_end PROPERTIES TIMEOUT 600)

# ToF crop/weed recognition (issue #8): features against PCL and known answers, and a small
# simulated row pass with bounded figures.
phenopod_add_test(crop_tests
  SOURCES
    unit/crop_features_test.cc
    unit/crop_pass_test.cc
    unit/crop_tracks_test.cc
    unit/crop_simd_test.cc
  DEPENDS phenopod_segment phenopod_simulate)
add_test(NAME crop_pass_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/crop_pass.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(crop_pass_end_to_end PROPERTIES TIMEOUT 300)

# Individual leaves from RGB-D frames (issue #9): known-answer measures and a simulated frame.
phenopod_add_test(leaves_tests
  SOURCES unit/leaves_segment_test.cc unit/leaves_mean_shift_test.cc
  DEPENDS phenopod_segment phenopod_simulate)
add_test(NAME leaves_cli_bad_input
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/leaves_bad_input.sh ${CMAKE_BINARY_DIR}/bin)
# Stem width from video (issue #10): the method's pieces, then a short simulated pass end to end
# with bounded figures, and bad input.
phenopod_add_test(stem_width_tests
  SOURCES unit/stem_width_method_test.cc
  DEPENDS phenopod_phenotype)
add_test(NAME stem_width_pass
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/stem_width_pass.sh ${CMAKE_BINARY_DIR}/bin)
set_tests_properties(stem_width_pass PROPERTIES TIMEOUT 300)
add_test(NAME stem_width_bad_input
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/stem_width_bad_input.sh ${CMAKE_BINARY_DIR}/bin)
set_tests_properties(stem_width_bad_input PROPERTIES TIMEOUT 300)

# The pod sample end to end (COLMAP SfM, PatchMatch, fusion) with bounded figures, and bad input.
add_test(NAME sample_pod_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/sample_pod.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(sample_pod_end_to_end PROPERTIES TIMEOUT 900)

phenopod_add_test(phenotype_tests
  SOURCES
    unit/phenotype_stem_test.cc
    unit/phenotype_leaf_test.cc
    unit/phenotype_nodes_test.cc
    unit/phenotype_tables_test.cc
  DEPENDS phenopod_phenotype)

# phenotype end to end on ground-truth labels of a simulated turntable scan: tables, rerun,
# evaluate, no-stem and corrupt inputs.
add_test(NAME phenotype_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/phenotype_end_to_end.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
set_tests_properties(phenotype_end_to_end PROPERTIES TIMEOUT 300)

# The uncalibrated pod mode (COLMAP mapper, metric from the rig baseline) on a small simulated
# scan, and the no-scale-cue error.
add_test(NAME pod_uncalibrated_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/pod_uncalibrated.sh ${CMAKE_BINARY_DIR}/bin)
set_tests_properties(pod_uncalibrated_end_to_end PROPERTIES TIMEOUT 600)
