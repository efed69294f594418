phenopod_add_library(phenopod_segment
  SOURCES src/segment.cc
  DEPENDS phenopod_core)
phenopod_add_executable(segment
  SOURCES src/main.cc
  DEPENDS phenopod_segment)
