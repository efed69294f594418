phenopod_add_library(phenopod_segment
  SOURCES src/segment.cc src/features.cc src/global_feature.cc src/svm.cc src/crf.cc
          src/train.cc src/evaluate.cc
          src/crop_cli.cc src/crop_evaluate.cc src/crop_features.cc src/crop_regions.cc src/crop_segment.cc src/crop_stage.cc src/crop_tracks.cc
          src/leaves.cc src/leaves_mean_shift.cc src/leaves_stage.cc
  # libsvm first: PCL's libpcl_ml.so carries its own, incompatible copy of libsvm's symbols
  # (svm_train, svm_save_model, ... on a different struct svm_model); whichever library comes
  # first on the link line wins at run time. With PCL first, svm_save_model crashed.
  DEPENDS phenopod::libsvm phenopod_core phenopod::pcl ${OpenCV_LIBS} OpenMP::OpenMP_CXX)
target_include_directories(phenopod_segment SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
# Where `segment.model` finds configs/models/ when the executable is not beside them.
target_compile_definitions(phenopod_segment PRIVATE PHENOPOD_CONFIG_DIR="${CMAKE_SOURCE_DIR}/configs")
phenopod_add_executable(segment
  SOURCES src/main.cc
  DEPENDS phenopod_segment)
# Benchmark driver of scripts/bench-segment (ours against PCL and libsvm in one run).
phenopod_add_executable(segment_bench
  SOURCES src/bench_main.cc
  DEPENDS phenopod_segment)
