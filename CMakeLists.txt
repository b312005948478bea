cmake_minimum_required(VERSION 3.20)
project(pilebed VERSION 0.1.0 LANGUAGES C CXX)

# Results must not depend on the machine that built them: no -march=native by
# default, and no fused multiply-add contraction (it changes rounding).
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
option(PILEBED_NATIVE "Tune for the build machine (-march=native); results may then differ between machines" OFF)

add_compile_options(-ffp-contract=off -fno-fast-math -Wall -Wextra)
if(PILEBED_NATIVE)
  add_compile_options(-march=native)
endif()
# AddressSanitizer and UndefinedBehaviorSanitizer (make test-sanitize, in its own build folder): every
# undefined behaviour stops the program, like a memory error, instead of being reported and passed over.
option(PILEBED_SANITIZE "Build with -fsanitize=address,undefined (slower; for make test-sanitize)" OFF)
if(PILEBED_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(GTest REQUIRED)
find_package(Boost 1.74 REQUIRED)  # header-only: Boost.Math's Student t (core/base/stats.cpp)

# Program version and git revision, recorded in every output file: regenerated at every build
# (cmake/version.cmake), and once now so that the header exists before the first build.
set(PILEBED_VERSION_HPP ${CMAKE_BINARY_DIR}/generated/pilebed/version.hpp)
set(PILEBED_VERSION_CMD ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DDST=${PILEBED_VERSION_HPP}
    -DPROJECT_VERSION=${PROJECT_VERSION} -P ${CMAKE_SOURCE_DIR}/cmake/version.cmake)
execute_process(COMMAND ${PILEBED_VERSION_CMD})
add_custom_target(pilebed_version ALL COMMAND ${PILEBED_VERSION_CMD} BYPRODUCTS ${PILEBED_VERSION_HPP}
  COMMENT "git revision -> pilebed/version.hpp")

# core/: layered libraries, each linking only what it needs, so that the linker refuses a call that points
# the wrong way; cmake/check_layers.cmake refuses an #include that does (at configure time, and as a test).
#   base     errors, progress, digests (libxxhash), ensemble statistics (Boost.Math), cores shared among stages (OpenMP)
#   engine   world, step, neighbour list, contact law, ledger (OpenMP; no HDF5, SQLite or JSON)
#   model    scene, materials, outlines and shape fitting, deposition, pile layouts, plug, stage state
#   measure  pile forces, the load beneath the tips, the plug
#   io       HDF5 wrapper, atomic files, checkpoints, H5MD views, XDMF, shapes file, SQLite index
#   phases   run loop, install / cure / load phases
# pilebed_core is all of them, for the stage mains and the tests.
find_package(PkgConfig REQUIRED)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
include(${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)
pilebed_check_layers(${CMAKE_SOURCE_DIR})
foreach(layer base engine model measure io phases)
  file(GLOB src CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/core/${layer}/*.cpp)
  add_library(pilebed_${layer} STATIC ${src})
  target_include_directories(pilebed_${layer} PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
endforeach()
target_link_libraries(pilebed_base PRIVATE PkgConfig::XXHASH Boost::headers OpenMP::OpenMP_CXX)
target_link_libraries(pilebed_engine PUBLIC pilebed_base OpenMP::OpenMP_CXX)
target_link_libraries(pilebed_model PUBLIC pilebed_engine nlohmann_json::nlohmann_json Eigen3::Eigen)
# A scene's "extends": "<scale>" names workflows/scales/<scale>.json of this source tree ($PILEBED_SCALES first).
set_source_files_properties(${CMAKE_SOURCE_DIR}/core/model/scene.cpp PROPERTIES
  COMPILE_DEFINITIONS PILEBED_SCALES_DIR="${CMAKE_SOURCE_DIR}/workflows/scales")
target_link_libraries(pilebed_measure PUBLIC pilebed_model)
target_link_libraries(pilebed_io PUBLIC pilebed_model PRIVATE ${HDF5_C_LIBRARIES} SQLite::SQLite3)
target_include_directories(pilebed_io PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(pilebed_phases PUBLIC pilebed_io pilebed_measure)
add_dependencies(pilebed_io pilebed_version)
add_library(pilebed_core INTERFACE)
target_link_libraries(pilebed_core INTERFACE pilebed_phases)

# stages/: thin mains, one executable each: stages/<name>.cpp -> pilebed-<name>;
# stages/common/: what the mains share (options, error policy, run log, index row).
file(GLOB PILEBED_STAGE_COMMON CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/stages/common/*.cpp)
add_library(pilebed_stage STATIC ${PILEBED_STAGE_COMMON})
add_dependencies(pilebed_stage pilebed_version)
target_link_libraries(pilebed_stage PUBLIC pilebed_core CLI11::CLI11)
file(GLOB PILEBED_STAGE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/stages/*.cpp)
foreach(src ${PILEBED_STAGE_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(pilebed-${name} ${src})
  target_link_libraries(pilebed-${name} PRIVATE pilebed_stage)
endforeach()

# tests/: GoogleTest, one file per module.
enable_testing()
file(GLOB PILEBED_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/*.cpp)
if(PILEBED_TEST_SOURCES)
  add_executable(pilebed_tests ${PILEBED_TEST_SOURCES})
  target_link_libraries(pilebed_tests PRIVATE pilebed_core GTest::gtest_main)
  # test_stage_kill.cpp compares two checkpoints object by object through the HDF5 C API.
  target_include_directories(pilebed_tests PRIVATE ${HDF5_INCLUDE_DIRS})
  target_link_libraries(pilebed_tests PRIVATE ${HDF5_C_LIBRARIES})
  target_compile_definitions(pilebed_tests PRIVATE
    PILEBED_SOURCE_DIR="${CMAKE_SOURCE_DIR}" PILEBED_BINARY_DIR="${CMAKE_BINARY_DIR}")
  include(GoogleTest)
  gtest_discover_tests(pilebed_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1200)
endif()
# The layering as a test too: a new wrong-way #include fails `make test` even without a reconfigure.
add_test(NAME Layers.IncludesPointDownOnly
  COMMAND ${CMAKE_COMMAND} -DPILEBED_ROOT=${CMAKE_SOURCE_DIR} -P ${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)
# ... and the check can fail: a fixture tree whose engine includes the I/O layer is refused.
add_test(NAME Layers.AWrongWayIncludeIsRefused
  COMMAND ${CMAKE_COMMAND} -DPILEBED_ROOT=${CMAKE_SOURCE_DIR}/tests/fixtures/layers_wrong_way
          -P ${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)
set_tests_properties(Layers.AWrongWayIncludeIsRefused PROPERTIES WILL_FAIL TRUE)
# python/: the package's tests (pytest, Debian's python3-pytest): `unit` without the stages (the make rules
# against the drivers' commands, the scene and case checks, the scripts reading through the package), `run` on a
# user's case outside the repository made end to end by workflows/pipeline.mk with the stages built here.
foreach(kind unit run)
  add_test(NAME Python.${kind} COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_SOURCE_DIR}/python/tests/${kind})
  set_tests_properties(Python.${kind} PROPERTIES TIMEOUT 900 ENVIRONMENT
    "PILEBED_BINARY_DIR=${CMAKE_BINARY_DIR};PYTHONPATH=${CMAKE_SOURCE_DIR}/python/src;OMP_WAIT_POLICY=passive")
endforeach()
