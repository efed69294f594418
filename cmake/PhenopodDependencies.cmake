# Finds every third-party dependency. Each failure names the Debian package that scripts/setup
# installs, so the fix is one command away.

function(phenopod_missing what package)
  message(FATAL_ERROR
    "phenopod: ${what} was not found. Install it with `sudo apt-get install ${package}`, "
    "or run scripts/setup, which installs every dependency.")
endfunction()

macro(phenopod_require_package name package)
  find_package(${name} ${ARGN} QUIET)
  if(NOT ${name}_FOUND)
    phenopod_missing("${name}" "${package}")
  endif()
endmacro()

find_package(Threads REQUIRED)

phenopod_require_package(Eigen3 libeigen3-dev 3.3 NO_MODULE)
phenopod_require_package(OpenMP libomp-dev COMPONENTS CXX)
phenopod_require_package(nlohmann_json nlohmann-json3-dev 3.2)
phenopod_require_package(yaml-cpp libyaml-cpp-dev)
phenopod_require_package(CLI11 libcli11-dev)
phenopod_require_package(fmt libfmt-dev)
phenopod_require_package(spdlog libspdlog-dev)
phenopod_require_package(GTest libgtest-dev)
phenopod_require_package(OpenSSL libssl-dev)
phenopod_require_package(Ceres libceres-dev)
phenopod_require_package(OpenCV libopencv-dev 4 COMPONENTS core imgproc imgcodecs video videoio calib3d)

# VTK (pulled in by PCL on Debian) needs MPI::MPI_C; find it first or generation fails.
phenopod_require_package(MPI "libopenmpi-dev (pulled in by libpcl-dev)" COMPONENTS C)
phenopod_require_package(PCL libpcl-dev 1.12
  COMPONENTS common io search kdtree features filters segmentation sample_consensus registration surface)

# FLANN and libsvm ship no CMake config on Debian: look for their headers and libraries directly.
find_path(FLANN_INCLUDE_DIR flann/flann.hpp)
find_library(FLANN_LIBRARY NAMES flann_cpp flann)
if(NOT FLANN_INCLUDE_DIR OR NOT FLANN_LIBRARY)
  phenopod_missing("FLANN" "libflann-dev")
endif()
find_path(LIBSVM_INCLUDE_DIR NAMES libsvm/svm.h)
find_library(LIBSVM_LIBRARY NAMES svm)
if(NOT LIBSVM_INCLUDE_DIR OR NOT LIBSVM_LIBRARY)
  phenopod_missing("libsvm" "libsvm-dev")
endif()
add_library(phenopod::libsvm INTERFACE IMPORTED)
target_include_directories(phenopod::libsvm SYSTEM INTERFACE ${LIBSVM_INCLUDE_DIR})
target_link_libraries(phenopod::libsvm INTERFACE ${LIBSVM_LIBRARY})

# PCL's exported variables are directory-style; wrap them in one target so our libraries link
# it like any other, and its headers are SYSTEM so -Werror stays on our code only.
add_library(phenopod::pcl INTERFACE IMPORTED)
target_include_directories(phenopod::pcl SYSTEM INTERFACE ${PCL_INCLUDE_DIRS})
target_link_libraries(phenopod::pcl INTERFACE ${PCL_LIBRARIES})
target_compile_definitions(phenopod::pcl INTERFACE ${PCL_DEFINITIONS})

# COLMAP is driven as a binary. The Debian 3.8 build has no CUDA; older versions lack options the
# reconstruct stage passes. The executables repeat this check at run time (core/colmap_tool.h).
set(PHENOPOD_MIN_COLMAP_VERSION "3.8")
find_program(COLMAP_EXECUTABLE colmap)
if(NOT COLMAP_EXECUTABLE)
  phenopod_missing("the colmap binary" "colmap")
endif()
execute_process(COMMAND ${COLMAP_EXECUTABLE} help OUTPUT_VARIABLE _colmap_help
  ERROR_VARIABLE _colmap_help RESULT_VARIABLE _colmap_rc TIMEOUT 60)
string(REGEX MATCH "COLMAP ([0-9]+\\.[0-9]+(\\.[0-9]+)?)" _colmap_match "${_colmap_help}")
set(COLMAP_VERSION "${CMAKE_MATCH_1}")
if(NOT COLMAP_VERSION)
  message(FATAL_ERROR "phenopod: could not read a version from `${COLMAP_EXECUTABLE} help`.")
endif()
if(COLMAP_VERSION VERSION_LESS PHENOPOD_MIN_COLMAP_VERSION)
  message(FATAL_ERROR "phenopod: COLMAP ${COLMAP_VERSION} at ${COLMAP_EXECUTABLE} is older than "
    "the required ${PHENOPOD_MIN_COLMAP_VERSION}.")
endif()
message(STATUS "phenopod: COLMAP ${COLMAP_VERSION} at ${COLMAP_EXECUTABLE}")

find_program(SNAKEMAKE_EXECUTABLE snakemake)
if(NOT SNAKEMAKE_EXECUTABLE)
  message(WARNING "phenopod: snakemake not found; campaign runs need it (apt-get install snakemake)")
endif()
