# The presets are configs/field.yaml and configs/greenhouse.yaml, embedded so the simulator
# works from any folder; editing them reconfigures.
file(READ ${CMAKE_SOURCE_DIR}/configs/field.yaml FIELD_YAML)
file(READ ${CMAKE_SOURCE_DIR}/configs/greenhouse.yaml GREENHOUSE_YAML)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/configs/field.yaml ${CMAKE_SOURCE_DIR}/configs/greenhouse.yaml)
configure_file(src/presets.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/presets.h @ONLY)

phenopod_add_library(phenopod_simulate
  SOURCES
    src/appearance.cc
    src/mesh.cc
    src/options.cc
    src/plant.cc
    src/render.cc
    src/rgbd.cc
    src/scene.cc
    src/sensors.cc
    src/scan_folder.cc
    src/scan_writer.cc
    src/tof.cc
    src/tof_scene.cc
    src/stem_video.cc
  DEPENDS phenopod_core ${OpenCV_LIBS} OpenMP::OpenMP_CXX)
target_include_directories(phenopod_simulate SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_include_directories(phenopod_simulate PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
phenopod_add_executable(simulate
  SOURCES src/main.cc
  DEPENDS phenopod_simulate)
