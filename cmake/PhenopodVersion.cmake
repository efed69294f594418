# Generates build_info.cc on every build, but only rewrites it when the commit changes, so a new
# commit is recorded in the provenance of every artefact without forcing full rebuilds.
set(PHENOPOD_BUILD_INFO_CC ${CMAKE_BINARY_DIR}/generated/build_info.cc)
add_custom_target(phenopod_build_info
  COMMAND ${CMAKE_COMMAND}
    -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
    -DOUTPUT=${PHENOPOD_BUILD_INFO_CC}
    -DVERSION=${PROJECT_VERSION}
    -DCOLMAP_MIN=${PHENOPOD_MIN_COLMAP_VERSION}
    -P ${CMAKE_SOURCE_DIR}/cmake/WriteBuildInfo.cmake
  BYPRODUCTS ${PHENOPOD_BUILD_INFO_CC}
  COMMENT "Recording phenopod version and git commit")
