cmake_minimum_required(VERSION 3.16)
project(excaplan_package_test LANGUAGES CXX)

# A downstream project: the same consumer built header-only and against excaplan::compiled.
# EXCAPLAN_CONSUMER_COMPILED_ONLY builds the second only (it then requires excaplan::compiled):
# the header-only build takes minutes, and one test of it is enough.
option(EXCAPLAN_CONSUMER_COMPILED_ONLY "Build package_consumer_compiled only" OFF)
set(_components ipopt nlopt json)
if(EXCAPLAN_EXTRA_COMPONENT)
  list(APPEND _components ${EXCAPLAN_EXTRA_COMPONENT})
endif()
if(EXCAPLAN_CONSUMER_COMPILED_ONLY)
  find_package(excaplan CONFIG REQUIRED COMPONENTS ${_components} compiled)
else()
  find_package(excaplan CONFIG REQUIRED COMPONENTS ${_components} OPTIONAL_COMPONENTS compiled)
  add_executable(package_consumer main.cpp)
  target_link_libraries(package_consumer PRIVATE excaplan::excaplan excaplan::json excaplan::ipopt excaplan::nlopt)
  target_compile_definitions(package_consumer PRIVATE EXCAPLAN_DATA_DIR="${excaplan_DATA_DIR}")
endif()

if(excaplan_compiled_FOUND)
  add_executable(package_consumer_compiled main.cpp)
  target_link_libraries(package_consumer_compiled PRIVATE excaplan::compiled)
  target_compile_definitions(package_consumer_compiled PRIVATE EXCAPLAN_DATA_DIR="${excaplan_DATA_DIR}")
endif()
