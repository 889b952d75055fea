cmake_minimum_required(VERSION 3.16)
project(excaplan_subproject_test LANGUAGES CXX)

# excaplan inside another project, the two ways a parent pulls in sources: add_subdirectory
# and FetchContent from a local path (EXCAPLAN_VIA). As a subproject it builds no tests,
# examples or benchmarks, installs nothing and leaves the build type alone.
set(EXCAPLAN_BUILD_COMPILED OFF CACHE BOOL "")
if(EXCAPLAN_VIA STREQUAL "fetchcontent")
  include(FetchContent)
  FetchContent_Declare(excaplan SOURCE_DIR ${EXCAPLAN_SOURCE})
  FetchContent_MakeAvailable(excaplan)
else()
  add_subdirectory(${EXCAPLAN_SOURCE} excaplan)
endif()
foreach(_target excaplan_test_support bench_mpc excaplan_sim)
  if(TARGET ${_target})
    message(FATAL_ERROR "excaplan as a subproject built its own ${_target}")
  endif()
endforeach()
if(CMAKE_BUILD_TYPE)
  message(FATAL_ERROR "excaplan as a subproject set CMAKE_BUILD_TYPE=${CMAKE_BUILD_TYPE}")
endif()

add_executable(subproject_consumer main.cpp)
target_link_libraries(subproject_consumer PRIVATE excaplan::excaplan)
