find_package(SQLite3 REQUIRED)  # reads the image ids from COLMAP's database
phenopod_add_library(phenopod_reconstruct
  SOURCES
    src/colmap_model.cc
    src/evaluate.cc
    src/fusion.cc
    src/metric_alignment.cc
    src/ingest.cc
    src/patch_match.cc
    src/pod.cc
    src/reconstruct.cc
    src/sfm.cc
    src/sgbm_baseline.cc
    src/turntable.cc
  DEPENDS phenopod_core phenopod::pcl ${OpenCV_LIBS} OpenMP::OpenMP_CXX SQLite::SQLite3)
target_include_directories(phenopod_reconstruct SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
phenopod_add_executable(reconstruct
  SOURCES src/main.cc
  DEPENDS phenopod_reconstruct)
# GCC 12 reports a false -Warray-bounds inside Eigen's Umeyama (instantiated by PCL's ICP
# headers) after inlining; it is not our code and -Werror would stop the build.
set_source_files_properties(src/turntable.cc src/sfm.cc src/metric_alignment.cc PROPERTIES COMPILE_OPTIONS -Wno-array-bounds)
