phenopod_add_library(phenopod_phenotype
  SOURCES src/phenotype.cc src/stem_width.cc src/stem_width_evaluate.cc
  DEPENDS phenopod_core ${OpenCV_LIBS})
target_include_directories(phenopod_phenotype SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
phenopod_add_executable(phenotype
  SOURCES src/main.cc
  DEPENDS phenopod_phenotype)
