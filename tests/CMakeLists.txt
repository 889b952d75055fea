include(Catch)

# The Catch2 main and the suite's shared helpers, compiled once. The runner is compiled without
# optimisation or sanitizers: it is Catch2's code, not the library's, and it was the slowest
# object of the sanitized build (docs/build-time.md).
add_library(excaplan_test_support OBJECT support/catch_main.cpp support/linear_algebra.cpp)
target_include_directories(excaplan_test_support PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(excaplan_test_support PRIVATE excaplan_project_deps Catch2::Catch2 excaplan_project_flags)
set_source_files_properties(support/catch_main.cpp PROPERTIES
  COMPILE_OPTIONS "-O0;$<$<BOOL:${EXCAPLAN_SANITIZE}>:-fno-sanitize=all>")

# Test files of one folder are compiled a few at a time in one translation unit: the suite's
# compile time is template instantiation, and files of one area instantiate mostly the same
# templates (docs/build-time.md). 1 compiles each file on its own.
set(EXCAPLAN_UNITY_TESTS 2 CACHE STRING "Test files per translation unit (1: one each)")

# Every folder tests/<area>/ with test_*.cpp files becomes one executable, excaplan_tests_<area>.
# Files named test_*_json.cpp, *_ipopt.cpp, *_nlopt.cpp need the component of that name and are
# skipped when it is missing.
file(GLOB _areas LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(area IN LISTS _areas)
  if(NOT IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${area} OR area MATCHES "^(support|package_test)$")
    continue()
  endif()
  file(GLOB _sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/test_*.cpp)
  if(NOT _sources)
    continue()
  endif()
  set(target excaplan_tests_${area})
  add_executable(${target} ${_sources} $<TARGET_OBJECTS:excaplan_test_support>)
  target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${target} PRIVATE excaplan_project_deps Catch2::Catch2 excaplan_project_flags)
  if(area IN_LIST EXCAPLAN_TEST_COMPILE_AREAS OR "all" IN_LIST EXCAPLAN_TEST_COMPILE_AREAS)
    target_compile_options(${target} PRIVATE ${EXCAPLAN_TEST_COMPILE_OPTIONS})
    # A test object has its own copies of the inline templates the library instantiates too
    # (Eigen's, the model's), and the linker keeps the first copy it meets: the test's, built
    # with these options. At -O0 the library would then run unoptimised code, 5-10 times
    # slower. The library's objects go first, so its copies win (docs/build-time.md).
    if(EXCAPLAN_USE_COMPILED AND EXCAPLAN_TEST_COMPILE_OPTIONS)
      target_link_options(${target} PRIVATE
        "LINKER:--whole-archive" "$<TARGET_FILE:excaplan_compiled>" "LINKER:--no-whole-archive")
    elseif(EXCAPLAN_TEST_COMPILE_OPTIONS AND NOT _warned_test_options)
      set(_warned_test_options TRUE)
      message(WARNING "EXCAPLAN_TEST_COMPILE_OPTIONS (${EXCAPLAN_TEST_COMPILE_OPTIONS}) without excaplan::compiled: "
                      "the header-only tests compile the library with them too (at -O0 they run 5-10 times slower)")
    endif()
  endif()
  target_compile_definitions(${target} PRIVATE
    EXCAPLAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}" EXCAPLAN_BINARY_DIR="${PROJECT_BINARY_DIR}")
  # (UNITY_BUILD_MODE GROUP needs CMake 3.18; older ones build each file alone.)
  if(EXCAPLAN_UNITY_TESTS GREATER 1 AND NOT CMAKE_VERSION VERSION_LESS 3.18)
    # A file that configures Eigen before including it (its allocation and assertion hooks),
    # replaces operator new, or checks what its includes reach on their own is its own unit.
    set(_units "")
    foreach(_source IN LISTS _sources)
      file(STRINGS ${_source} _own_unit
           REGEX "^#define (EIGEN_|eigen_)|allocation_counter[.]hpp|own translation unit")
      if(NOT _own_unit)
        list(APPEND _units ${_source})
      endif()
    endforeach()
    # Round robin over the sorted files, so that neighbours (often the heaviest pair of an
    # area) land in different units.
    list(LENGTH _units _count)
    math(EXPR _groups "(${_count} + ${EXCAPLAN_UNITY_TESTS} - 1) / ${EXCAPLAN_UNITY_TESTS}")
    if(_groups EQUAL 0)
      set(_groups 1)
    endif()
    set(_index 0)
    foreach(_source IN LISTS _units)
      math(EXPR _group "${_index} % ${_groups}")
      set_source_files_properties(${_source} PROPERTIES UNITY_GROUP ${area}_${_group})
      math(EXPR _index "${_index} + 1")
    endforeach()
    set_target_properties(${target} PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
  endif()
  catch_discover_tests(${target} TEST_PREFIX "${area}/" PROPERTIES LABELS ${area})
endforeach()

# ---- subproject tests: add_subdirectory and FetchContent from this source tree ---------------
foreach(via subdirectory fetchcontent)
  set(_dir ${CMAKE_CURRENT_BINARY_DIR}/subproject_${via})
  add_test(NAME subproject/${via}_configure
    COMMAND ${CMAKE_COMMAND} -S ${CMAKE_CURRENT_SOURCE_DIR}/subproject_test -B ${_dir} -G ${CMAKE_GENERATOR}
            -DEXCAPLAN_SOURCE=${PROJECT_SOURCE_DIR} -DEXCAPLAN_VIA=${via})
  add_test(NAME subproject/${via}_build COMMAND ${CMAKE_COMMAND} --build ${_dir})
  add_test(NAME subproject/${via}_run COMMAND ${_dir}/subproject_consumer)
  set_tests_properties(subproject/${via}_configure PROPERTIES FIXTURES_SETUP subproject_${via}_configured LABELS package)
  set_tests_properties(subproject/${via}_build PROPERTIES FIXTURES_REQUIRED subproject_${via}_configured
                       FIXTURES_SETUP subproject_${via}_built LABELS package)
  set_tests_properties(subproject/${via}_run PROPERTIES FIXTURES_REQUIRED subproject_${via}_built LABELS package)
endforeach()

# ---- package test: install into a staging prefix, then build a consumer against it -------------
if(EXCAPLAN_INSTALL)
  set(_stage ${CMAKE_CURRENT_BINARY_DIR}/package_stage)
  set(_consumer ${CMAKE_CURRENT_BINARY_DIR}/package_consumer)
  add_test(NAME package/install
    COMMAND ${CMAKE_COMMAND} --install ${PROJECT_BINARY_DIR} --prefix ${_stage})
  add_test(NAME package/configure
    COMMAND ${CMAKE_COMMAND} -S ${CMAKE_CURRENT_SOURCE_DIR}/package_test -B ${_consumer}
            -G ${CMAKE_GENERATOR} -DCMAKE_PREFIX_PATH=${_stage} -DCMAKE_BUILD_TYPE=Release
            # -O1: the header-only consumer is the suite's longest compile, and the test asks that
            # the installed package builds, links and runs, not how fast the result is.
            "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -DNDEBUG")
  add_test(NAME package/build COMMAND ${CMAKE_COMMAND} --build ${_consumer})
  add_test(NAME package/run COMMAND ${_consumer}/package_consumer ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json)
  if(TARGET excaplan_compiled)
    add_test(NAME package/run_compiled COMMAND ${_consumer}/package_consumer_compiled ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json)
    set_tests_properties(package/run_compiled PROPERTIES FIXTURES_REQUIRED excaplan_consumer_built LABELS package)
  endif()
  add_test(NAME package/unknown_component
    COMMAND ${CMAKE_COMMAND} -S ${CMAKE_CURRENT_SOURCE_DIR}/package_test
            -B ${CMAKE_CURRENT_BINARY_DIR}/package_bad -G ${CMAKE_GENERATOR}
            -DCMAKE_PREFIX_PATH=${_stage} -DEXCAPLAN_EXTRA_COMPONENT=warp_drive)
  set_tests_properties(package/unknown_component PROPERTIES
    WILL_FAIL FALSE PASS_REGULAR_EXPRESSION "Unknown excaplan component 'warp_drive'")
  set_tests_properties(package/install PROPERTIES FIXTURES_SETUP excaplan_staged)
  set_tests_properties(package/configure PROPERTIES
    FIXTURES_REQUIRED excaplan_staged FIXTURES_SETUP excaplan_consumer_configured)
  set_tests_properties(package/build PROPERTIES
    FIXTURES_REQUIRED "excaplan_staged;excaplan_consumer_configured" FIXTURES_SETUP excaplan_consumer_built)
  set_tests_properties(package/run PROPERTIES FIXTURES_REQUIRED excaplan_consumer_built)
  set_tests_properties(package/unknown_component PROPERTIES FIXTURES_REQUIRED excaplan_staged)
  set_tests_properties(package/install package/configure package/build package/run
    package/unknown_component PROPERTIES LABELS package)
  # The header-only consumer's build is the longest test (minutes): a high cost makes ctest start
  # its chain first, so that it overlaps the rest of the suite instead of trailing it.
  set_tests_properties(package/install package/configure package/build PROPERTIES COST 10000)
endif()

# ---- build-tree test: a consumer configured against this build directory (excaplan_DIR) -------
# The build directory is a package too (CMakeLists.txt exports it, with or without
# EXCAPLAN_INSTALL). Only the consumer of excaplan::compiled is built: the header-only one is
# the package test's, and it takes minutes.
if(TARGET excaplan_compiled)
  set(_bt_consumer ${CMAKE_CURRENT_BINARY_DIR}/build_tree_consumer)
  add_test(NAME build_tree/configure
    COMMAND ${CMAKE_COMMAND} -S ${CMAKE_CURRENT_SOURCE_DIR}/package_test -B ${_bt_consumer}
            -G ${CMAKE_GENERATOR} -Dexcaplan_DIR=${PROJECT_BINARY_DIR} -DCMAKE_BUILD_TYPE=Release
            "-DCMAKE_CXX_FLAGS_RELEASE=-O1 -DNDEBUG" -DEXCAPLAN_CONSUMER_COMPILED_ONLY=ON)
  add_test(NAME build_tree/build COMMAND ${CMAKE_COMMAND} --build ${_bt_consumer})
  add_test(NAME build_tree/run
    COMMAND ${_bt_consumer}/package_consumer_compiled ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json)
  set_tests_properties(build_tree/configure PROPERTIES FIXTURES_SETUP excaplan_build_tree_configured)
  set_tests_properties(build_tree/build PROPERTIES
    FIXTURES_REQUIRED excaplan_build_tree_configured FIXTURES_SETUP excaplan_build_tree_built)
  set_tests_properties(build_tree/run PROPERTIES FIXTURES_REQUIRED excaplan_build_tree_built)
  set_tests_properties(build_tree/configure build_tree/build build_tree/run PROPERTIES LABELS package)
endif()

# ---- API reference: the docs target must run without a single Doxygen warning ------------------
# (docs/Doxyfile.in sets WARN_AS_ERROR=FAIL_ON_WARNINGS; the regular expression is a second net.)
if(TARGET docs)
  add_test(NAME docs/doxygen COMMAND ${CMAKE_COMMAND} --build ${PROJECT_BINARY_DIR} --target docs)
  set_tests_properties(docs/doxygen PROPERTIES LABELS docs FAIL_REGULAR_EXPRESSION ": (warning|error): ")
endif()
