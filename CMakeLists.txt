cmake_minimum_required(VERSION 3.16)
project(excaplan VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Real-time motion planning for hydraulic excavators (header-only)")

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(EXCAPLAN_TOP_LEVEL OFF)
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  set(EXCAPLAN_TOP_LEVEL ON)
endif()

option(EXCAPLAN_BUILD_TESTS "Build the unit tests" ${EXCAPLAN_TOP_LEVEL})
option(EXCAPLAN_BUILD_BENCHMARKS "Build the Google Benchmark binaries" ${EXCAPLAN_TOP_LEVEL})
option(EXCAPLAN_BUILD_EXAMPLES "Build the example programs" ${EXCAPLAN_TOP_LEVEL})
option(EXCAPLAN_INSTALL "Generate the install target" ${EXCAPLAN_TOP_LEVEL})
option(EXCAPLAN_SANITIZE "Build own targets with ASan and UBSan" OFF)
option(EXCAPLAN_BUILD_COMPILED
  "Build excaplan::compiled: the double-precision definitions compiled once (see docs/build-time.md)" ON)
option(EXCAPLAN_USE_COMPILED "Build the tests, examples and benchmarks against excaplan::compiled" ON)

# A default build type only for a top-level build: a parent project decides its own.
if(EXCAPLAN_TOP_LEVEL AND NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# ---- core: header-only, Eigen only -------------------------------------------------------------
add_library(excaplan INTERFACE)
add_library(excaplan::excaplan ALIAS excaplan)
target_compile_features(excaplan INTERFACE cxx_std_17)
target_include_directories(excaplan INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(excaplan INTERFACE Eigen3::Eigen)
set_target_properties(excaplan PROPERTIES EXPORT_NAME excaplan)

# ---- optional components -----------------------------------------------------------------------
set(EXCAPLAN_COMPONENTS "")

find_package(nlohmann_json 3.2 QUIET)
if(nlohmann_json_FOUND)
  add_library(excaplan_json INTERFACE)
  add_library(excaplan::json ALIAS excaplan_json)
  target_link_libraries(excaplan_json INTERFACE excaplan nlohmann_json::nlohmann_json)
  set_target_properties(excaplan_json PROPERTIES EXPORT_NAME json)
  list(APPEND EXCAPLAN_COMPONENTS json)
endif()

find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(IPOPT QUIET IMPORTED_TARGET ipopt)
endif()
if(IPOPT_FOUND)
  add_library(excaplan_ipopt INTERFACE)
  add_library(excaplan::ipopt ALIAS excaplan_ipopt)
  target_link_libraries(excaplan_ipopt INTERFACE excaplan PkgConfig::IPOPT)
  target_compile_definitions(excaplan_ipopt INTERFACE EXCAPLAN_HAS_IPOPT=1)
  set_target_properties(excaplan_ipopt PROPERTIES EXPORT_NAME ipopt)
  list(APPEND EXCAPLAN_COMPONENTS ipopt)
endif()

find_package(NLopt QUIET)
if(NLopt_FOUND)
  add_library(excaplan_nlopt INTERFACE)
  add_library(excaplan::nlopt ALIAS excaplan_nlopt)
  target_link_libraries(excaplan_nlopt INTERFACE excaplan NLopt::nlopt)
  target_compile_definitions(excaplan_nlopt INTERFACE EXCAPLAN_HAS_NLOPT=1)
  set_target_properties(excaplan_nlopt PROPERTIES EXPORT_NAME nlopt)
  list(APPEND EXCAPLAN_COMPONENTS nlopt)
endif()
message(STATUS "excaplan components: core ${EXCAPLAN_COMPONENTS}")

# Flags for the project's own binaries (never put on the INTERFACE targets).
add_library(excaplan_project_flags INTERFACE)
target_compile_options(excaplan_project_flags INTERFACE -Wall -Wextra -Wpedantic -Werror)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12)
  # GCC 12 reports false positives inside Eigen's vectorized small-vector code at -O2 and above.
  target_compile_options(excaplan_project_flags INTERFACE
    -Wno-array-bounds -Wno-stringop-overflow -Wno-maybe-uninitialized)
endif()
# Options for some test areas only, after the build type's: scripts/test.sh and .ci/run compile
# the tests at -O0 against the optimised excaplan::compiled, which the tests link first so that
# its copies of shared templates are the ones kept (docs/build-time.md).
set(EXCAPLAN_TEST_COMPILE_OPTIONS "" CACHE STRING "Extra compile options of the test areas in EXCAPLAN_TEST_COMPILE_AREAS")
set(EXCAPLAN_TEST_COMPILE_AREAS "" CACHE STRING "Test areas (tests/<area>) that get EXCAPLAN_TEST_COMPILE_OPTIONS, or all")

if(EXCAPLAN_SANITIZE)
  # UBSan without its alignment and null checks: under GCC those two instrument every memory
  # access of the Eigen code and double the compile time (docs/build-time.md), and ASan already
  # reports a null dereference, and Eigen's aligned loads fault on a misaligned address.
  target_compile_options(excaplan_project_flags INTERFACE
    -fsanitize=address,undefined -fno-sanitize=alignment,null -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(excaplan_project_flags INTERFACE
    -fsanitize=address,undefined -fno-sanitize-recover=all)
endif()

# ---- optional compiled mode: excaplan::compiled -------------------------------------------------
# The headers' .hxx definitions (src/**/*.cpp include one each) built once, with the components
# found above; its users get EXCAPLAN_COMPILED and see declarations only.
if(EXCAPLAN_BUILD_COMPILED)
  file(GLOB_RECURSE _compiled_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
  if(NOT TARGET excaplan::json)
    list(FILTER _compiled_sources EXCLUDE REGEX "/src/io/")
  endif()
  add_library(excaplan_compiled STATIC ${_compiled_sources})
  add_library(excaplan::compiled ALIAS excaplan_compiled)
  target_compile_definitions(excaplan_compiled PUBLIC EXCAPLAN_COMPILED)
  target_link_libraries(excaplan_compiled PUBLIC excaplan)
  # The project's flags as compile options, not as a link to excaplan_project_flags: a static
  # library passes even its private links on to its users, and the build tree's export (below)
  # would then need that internal target exported too. Its link options (the sanitizers) concern
  # the programs only, and those link excaplan_project_flags themselves.
  target_compile_options(excaplan_compiled PRIVATE
    $<TARGET_PROPERTY:excaplan_project_flags,INTERFACE_COMPILE_OPTIONS>)
  foreach(component IN LISTS EXCAPLAN_COMPONENTS)
    target_link_libraries(excaplan_compiled PUBLIC excaplan_${component})
  endforeach()
  set_target_properties(excaplan_compiled PROPERTIES EXPORT_NAME compiled POSITION_INDEPENDENT_CODE ON)
  # Its sources are compiled a few at a time in one translation unit: they instantiate many of
  # the same model and Eigen templates, and in the header-only mode every definition already
  # shares one translation unit with all the others (docs/build-time.md).
  set(EXCAPLAN_UNITY_COMPILED 2 CACHE STRING "excaplan::compiled sources per translation unit (1: one each)")
  if(EXCAPLAN_UNITY_COMPILED GREATER 1)
    set_target_properties(excaplan_compiled PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${EXCAPLAN_UNITY_COMPILED})
  endif()
  set(EXCAPLAN_COMPILED_WITH ${EXCAPLAN_COMPONENTS})
  list(APPEND EXCAPLAN_COMPONENTS compiled)
  message(STATUS "excaplan::compiled: ${EXCAPLAN_COMPILED_WITH}")
elseif(EXCAPLAN_USE_COMPILED)
  set(EXCAPLAN_USE_COMPILED OFF)
endif()

# What the project's own tests, examples and benchmarks link.
add_library(excaplan_project_deps INTERFACE)
if(EXCAPLAN_USE_COMPILED)
  target_link_libraries(excaplan_project_deps INTERFACE excaplan_compiled)
else()
  target_link_libraries(excaplan_project_deps INTERFACE excaplan)
  foreach(component IN LISTS EXCAPLAN_COMPONENTS)
    target_link_libraries(excaplan_project_deps INTERFACE excaplan_${component})
  endforeach()
endif()

# ---- install -----------------------------------------------------------------------------------
# One export set per part: excaplanTargets (core) and excaplan_<component>Targets, so that the
# package config loads only the components a consumer asks for. The version file serves the
# install tree and the build tree (below) alike.
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/excaplanConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
if(EXCAPLAN_INSTALL)
  set(EXCAPLAN_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/excaplan/cmake)
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(DIRECTORY data/ DESTINATION ${CMAKE_INSTALL_DATADIR}/excaplan)
  install(TARGETS excaplan EXPORT excaplanTargets)
  install(EXPORT excaplanTargets NAMESPACE excaplan:: DESTINATION ${EXCAPLAN_CMAKE_DIR})
  foreach(component IN LISTS EXCAPLAN_COMPONENTS)
    install(TARGETS excaplan_${component} EXPORT excaplan_${component}Targets
            ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
    install(EXPORT excaplan_${component}Targets NAMESPACE excaplan::
            DESTINATION ${EXCAPLAN_CMAKE_DIR})
  endforeach()
  # The installed config is generated apart from the build tree's (below), which has the same name.
  set(EXCAPLAN_DATA_DIR ${CMAKE_INSTALL_DATADIR}/excaplan)
  configure_package_config_file(cmake/excaplanConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/cmake/install/excaplanConfig.cmake
    INSTALL_DESTINATION ${EXCAPLAN_CMAKE_DIR}
    PATH_VARS EXCAPLAN_DATA_DIR)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/cmake/install/excaplanConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/excaplanConfigVersion.cmake
          DESTINATION ${EXCAPLAN_CMAKE_DIR})
endif()

# ---- build tree as a package: cmake -Dexcaplan_DIR=<this build directory> ---------------------
# The same target files as the install tree, written into the build directory, next to a config
# whose data directory is the source tree's data/. export(TARGETS) rather than export(EXPORT): an
# export set exists only where install(TARGETS ... EXPORT) made one, i.e. with EXCAPLAN_INSTALL
# ON, and creating one just to export it would add install rules to a parent project that did
# not ask for them. export(TARGETS) needs no install rules, so one code path serves both cases,
# and its per-part files and names are those of the install block above.
export(TARGETS excaplan NAMESPACE excaplan:: FILE ${CMAKE_CURRENT_BINARY_DIR}/excaplanTargets.cmake)
foreach(component IN LISTS EXCAPLAN_COMPONENTS)
  export(TARGETS excaplan_${component} NAMESPACE excaplan::
         FILE ${CMAKE_CURRENT_BINARY_DIR}/excaplan_${component}Targets.cmake)
endforeach()
set(EXCAPLAN_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)
configure_package_config_file(cmake/excaplanConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/excaplanConfig.cmake
  INSTALL_DESTINATION ${CMAKE_CURRENT_BINARY_DIR}
  INSTALL_PREFIX ${CMAKE_CURRENT_BINARY_DIR}
  PATH_VARS EXCAPLAN_DATA_DIR)

# ---- API reference: the docs target (Doxygen) ---------------------------------------------------
option(EXCAPLAN_BUILD_DOCS "Add the docs target: the Doxygen API reference" ${EXCAPLAN_TOP_LEVEL})
if(EXCAPLAN_BUILD_DOCS)
  find_package(Doxygen QUIET)
  if(DOXYGEN_FOUND)
    set(EXCAPLAN_DOCS_OUTPUT_DIR ${CMAKE_CURRENT_BINARY_DIR}/docs)
    configure_file(docs/Doxyfile.in ${CMAKE_CURRENT_BINARY_DIR}/Doxyfile @ONLY)
    add_custom_target(docs
      COMMAND Doxygen::doxygen ${CMAKE_CURRENT_BINARY_DIR}/Doxyfile
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
      COMMENT "Doxygen: API reference in ${EXCAPLAN_DOCS_OUTPUT_DIR}/html"
      VERBATIM)
  else()
    message(STATUS "excaplan: Doxygen not found (Debian: doxygen): the docs target is unavailable")
  endif()
endif()

# Tests, benchmarks and examples are optional: a missing dependency skips them with a message.
if(EXCAPLAN_BUILD_TESTS)
  find_package(Catch2 2 QUIET)
  if(Catch2_FOUND)
    enable_testing()
    add_subdirectory(tests)
  else()
    message(WARNING "excaplan: Catch2 2 not found (Debian: catch2): the tests are not built")
  endif()
endif()
if(EXCAPLAN_BUILD_BENCHMARKS)
  find_package(benchmark 1.5 QUIET)
  if(benchmark_FOUND)
    add_subdirectory(benchmarks)
  else()
    message(WARNING "excaplan: Google Benchmark not found (Debian: libbenchmark-dev): the benchmarks are not built")
  endif()
endif()
if(EXCAPLAN_BUILD_EXAMPLES)
  if(TARGET excaplan::json)
    add_subdirectory(examples)
  else()
    message(WARNING "excaplan: nlohmann-json not found (Debian: nlohmann-json3-dev): the examples are not built")
  endif()
endif()
