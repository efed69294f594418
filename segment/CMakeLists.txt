phenopod_add_library(phenopod_segment
  SOURCES src/segment.cc
    src/crop_cli.cc src/crop_evaluate.cc src/crop_features.cc src/crop_segment.cc src/crop_stage.cc
  DEPENDS phenopod_core phenopod::pcl ${OpenCV_LIBS} OpenMP::OpenMP_CXX)
target_include_directories(phenopod_segment SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
phenopod_add_executable(segment
  SOURCES src/main.cc
  DEPENDS phenopod_segment)
