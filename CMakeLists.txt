cmake_minimum_required(VERSION 3.22)

# C is enabled on purpose: on Debian, find_package(PCL) loads VTK, whose VTK::mpi target needs
# MPI::MPI_C, and that only resolves when C is an enabled language (see shared/DESIGN.md).
project(phenopod VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

# Every executable lands in <build>/bin so scripts and the workflow find them in one place.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Eigen alignment across the PCL boundary. Debian builds PCL 1.13 as C++14 at the default x86-64
# flags; C++17 code would otherwise use aligned operator new for Eigen members while PCL's
# compiled code frees with the plain one. PCL 1.14 added exactly this define upstream. We do not
# pass -march=native anywhere for the same reason. tests/unit/pcl_boundary_test.cc guards it
# under AddressSanitizer.
add_compile_definitions(EIGEN_HAS_CXX17_OVERALIGN=0)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(PhenopodDependencies)
include(PhenopodWarnings)
include(PhenopodVersion)

enable_testing()

add_subdirectory(core)
add_subdirectory(reconstruct)
add_subdirectory(segment)
add_subdirectory(phenotype)
add_subdirectory(simulate)
add_subdirectory(tests)
