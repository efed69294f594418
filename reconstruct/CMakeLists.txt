phenopod_add_library(phenopod_reconstruct
  SOURCES src/reconstruct.cc
  DEPENDS phenopod_core)
phenopod_add_executable(reconstruct
  SOURCES src/main.cc
  DEPENDS phenopod_reconstruct)
