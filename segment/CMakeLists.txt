phenopod_add_library(phenopod_segment
  SOURCES src/segment.cc src/leaves.cc src/leaves_stage.cc
  DEPENDS phenopod_core ${OpenCV_LIBS})
target_include_directories(phenopod_segment SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
phenopod_add_executable(segment
  SOURCES src/main.cc
  DEPENDS phenopod_segment)
