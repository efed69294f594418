phenopod_add_library(phenopod_phenotype
  SOURCES
    src/evaluate.cc
    src/leaves.cc
    src/nodes.cc
    src/phenotype.cc
    src/plant.cc
    src/smoothing.cc
    src/stem.cc
    src/stem_width.cc
    src/stem_width_evaluate.cc
    src/tables.cc
    src/traits.cc
  DEPENDS phenopod_core phenopod::pcl Ceres::ceres ${OpenCV_LIBS} OpenMP::OpenMP_CXX)
target_include_directories(phenopod_phenotype SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
phenopod_add_executable(phenotype
  SOURCES src/main.cc
  DEPENDS phenopod_phenotype)
