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
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(GTest REQUIRED)

# Program version and git revision, recorded in every output file.
execute_process(COMMAND git rev-parse --short=12 HEAD
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE PILEBED_GIT_REV
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
execute_process(COMMAND git status --porcelain --untracked-files=no
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE PILEBED_GIT_DIRTY
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT PILEBED_GIT_REV)
  set(PILEBED_GIT_REV "unknown")
elseif(PILEBED_GIT_DIRTY)
  set(PILEBED_GIT_REV "${PILEBED_GIT_REV}-dirty")
endif()
configure_file(core/version.hpp.in ${CMAKE_BINARY_DIR}/generated/pilebed/version.hpp @ONLY)

# core/: the engine and I/O library every stage links. One module per file pair.
file(GLOB PILEBED_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/core/*.cpp)
add_library(pilebed_core STATIC ${PILEBED_CORE_SOURCES})
target_include_directories(pilebed_core PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_include_directories(pilebed_core PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(pilebed_core PUBLIC OpenMP::OpenMP_CXX Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE ${HDF5_C_LIBRARIES} SQLite::SQLite3)

# stages/: thin mains, one executable each: stages/<name>.cpp -> pilebed-<name>;
# stages/common/: what the mains share (options, error policy, run log, index row).
file(GLOB PILEBED_STAGE_COMMON CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/stages/common/*.cpp)
add_library(pilebed_stage STATIC ${PILEBED_STAGE_COMMON})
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
  target_compile_definitions(pilebed_tests PRIVATE
    PILEBED_SOURCE_DIR="${CMAKE_SOURCE_DIR}" PILEBED_BINARY_DIR="${CMAKE_BINARY_DIR}")
  include(GoogleTest)
  gtest_discover_tests(pilebed_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1200)
endif()
