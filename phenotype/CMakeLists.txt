phenopod_add_library(phenopod_phenotype
  SOURCES src/phenotype.cc
  DEPENDS phenopod_core)
phenopod_add_executable(phenotype
  SOURCES src/main.cc
  DEPENDS phenopod_phenotype)
