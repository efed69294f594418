phenopod_add_library(phenopod_core
  SOURCES
    src/atomic_file.cc
    src/camera_model.cc
    src/labels.cc
    src/cli.cc
    src/colmap_tool.cc
    src/config.cc
    src/config_subtree.cc
    src/geometry.cc
    src/hash.cc
    src/json_io.cc
    src/logging.cc
    src/pcd.cc
    src/ply.cc
    src/scan.cc
    src/stage.cc
    ${PHENOPOD_BUILD_INFO_CC}
  DEPENDS
    Eigen3::Eigen nlohmann_json::nlohmann_json yaml-cpp CLI11::CLI11 spdlog::spdlog fmt::fmt
    OpenSSL::Crypto Threads::Threads)
add_dependencies(phenopod_core phenopod_build_info)
set_source_files_properties(${PHENOPOD_BUILD_INFO_CC} PROPERTIES GENERATED TRUE)
