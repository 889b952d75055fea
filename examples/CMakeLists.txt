
# Example programs: examples/NN_<name>.cpp builds the program excaplan_<name>.
file(GLOB _examples CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/[0-9][0-9]_*.cpp)
foreach(src IN LISTS _examples)
  get_filename_component(stem ${src} NAME_WE)
  string(REGEX REPLACE "^[0-9][0-9]_" "" name ${stem})
  add_executable(excaplan_${name} ${src})
  target_link_libraries(excaplan_${name} PRIVATE excaplan_project_deps excaplan_project_flags)
  target_compile_definitions(excaplan_${name} PRIVATE EXCAPLAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()

if(EXCAPLAN_BUILD_TESTS)
  # Plans the deep scenario's first cycle and drives the simulated machine along it; exits 0
  # if the tip followed within 5 cm RMS.
  add_test(NAME examples/quickstart COMMAND excaplan_quickstart --deterministic)
  set_tests_properties(examples/quickstart PROPERTIES LABELS examples)
  add_test(NAME examples/inspect
    COMMAND excaplan_inspect --q-theta 1.2,-0.761,2.096,-0.134 --qdot-theta 0.1,0.2,-0.1,0.3)
  set_tests_properties(examples/inspect PROPERTIES
    PASS_REGULAR_EXPRESSION "\"h_L\"" LABELS examples)
  add_test(NAME examples/inspect_machine_file
    COMMAND excaplan_inspect --machine ${PROJECT_SOURCE_DIR}/data/hx300l_class.json --q-L 0,3.0,3.5,2.2)
  set_tests_properties(examples/inspect_machine_file PROPERTIES
    PASS_REGULAR_EXPRESSION "\"M_L\"" LABELS examples)
  add_test(NAME examples/inspect_out_of_stroke COMMAND excaplan_inspect --q-L 0,3.0,5.0,2.2)
  set_tests_properties(examples/inspect_out_of_stroke PROPERTIES WILL_FAIL TRUE LABELS examples)
  add_test(NAME examples/inspect_bad_number COMMAND excaplan_inspect --q-theta 0,nan,1,0)
  set_tests_properties(examples/inspect_bad_number PROPERTIES WILL_FAIL TRUE LABELS examples)
endif()

if(EXCAPLAN_BUILD_TESTS)
  add_test(NAME examples/plan_shallow
    COMMAND excaplan_plan --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json --backend ipopt
            --out ${PROJECT_BINARY_DIR}/examples_out/plan_shallow)
  set_tests_properties(examples/plan_shallow PROPERTIES LABELS examples)
  foreach(program plan sim)
    add_test(NAME examples/${program}_bad_key
      COMMAND excaplan_${program} --scenario ${PROJECT_SOURCE_DIR}/tests/data/bad_key_scenario.json
              --out ${PROJECT_BINARY_DIR}/examples_out/bad)
    # Non-zero exit with a message naming the key.
    set_tests_properties(examples/${program}_bad_key PROPERTIES LABELS examples
      PASS_REGULAR_EXPRESSION "terrain.x_maxx")
  endforeach()
  add_test(NAME examples/plan_deep_nlopt
    COMMAND excaplan_plan --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/deep.json --backend nlopt
            --out ${PROJECT_BINARY_DIR}/examples_out/plan_deep_nlopt)
  set_tests_properties(examples/plan_deep_nlopt PROPERTIES LABELS examples)
  add_test(NAME examples/plan_bad_backend
    COMMAND excaplan_plan --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json --backend snopt
            --out ${PROJECT_BINARY_DIR}/examples_out/bad)
  # Non-zero exit with a message naming the back end.
  set_tests_properties(examples/plan_bad_backend PROPERTIES LABELS examples
    PASS_REGULAR_EXPRESSION "unknown NLP back end 'snopt'")
  # One closed-loop pass; passes if the program exits 0 and writes its summary with status ok.
  set(_sim_out ${PROJECT_BINARY_DIR}/examples_out/sim_shallow_one_pass)
  add_test(NAME examples/sim_shallow_one_pass
    COMMAND ${CMAKE_COMMAND} -DOUT=${_sim_out} "-DFILES=summary.json;log.csv;terrain.csv"
            -DMATCH_FILE=summary.json "-DMATCH=\"status\": \"(max_passes|target_reached)\""
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json
            --passes 1 --out ${_sim_out})
  set_tests_properties(examples/sim_shallow_one_pass PROPERTIES LABELS examples)
  # --passes auto digs a small trench until the goal is reached (or says why not).
  set(_auto_out ${PROJECT_BINARY_DIR}/examples_out/sim_small_trench_auto)
  add_test(NAME examples/sim_small_trench_auto
    COMMAND ${CMAKE_COMMAND} -DOUT=${_auto_out} "-DFILES=summary.json;log.csv;terrain.csv"
            -DMATCH_FILE=summary.json "-DMATCH=\"status\": \"target_reached\""
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/tests/data/small_trench.json
            --passes auto --log-every 50 --deterministic --out ${_auto_out})
  set_tests_properties(examples/sim_small_trench_auto PROPERTIES LABELS examples)
  foreach(bad 0 -1 two)
    add_test(NAME examples/sim_bad_passes_${bad}
      COMMAND ${CMAKE_COMMAND} -DEXIT=2 "-DMATCH=--passes takes a positive integer or auto"
              -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
              $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/tests/data/small_trench.json
              --passes ${bad} --out ${PROJECT_BINARY_DIR}/examples_out/bad)
    set_tests_properties(examples/sim_bad_passes_${bad} PROPERTIES LABELS examples)
  endforeach()
endif()

if(EXCAPLAN_BUILD_TESTS)
  # excaplan_sweep: a small sweep in two worker processes writes its rows and
  # summary; two shards merge into the whole sweep; bad arguments exit 2 with a message.
  set(_sweep ${PROJECT_BINARY_DIR}/examples_out/sweep)
  add_test(NAME examples/sweep_small
    COMMAND ${CMAKE_COMMAND} -DOUT=${_sweep}/small "-DFILES=rows.csv;summary.json"
            -DMATCH_FILE=summary.json "-DMATCH=\"scenarios\": 4"
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sweep> --count 4 --seed 1 --jobs 2 --timeout 120 --out ${_sweep}/small)
  foreach(k 1 2)
    add_test(NAME examples/sweep_shard_${k}
      COMMAND ${CMAKE_COMMAND} -DOUT=${_sweep}/shard_${k} "-DFILES=rows.csv;summary.json"
              -DMATCH_FILE=summary.json "-DMATCH=\"shard\": \"${k}/2\""
              -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
              $<TARGET_FILE:excaplan_sweep> --count 2 --seed 3 --shard ${k}/2 --timeout 120 --out ${_sweep}/shard_${k})
    set_tests_properties(examples/sweep_shard_${k} PROPERTIES FIXTURES_SETUP sweep_shards)
  endforeach()
  # The merge holds both indices, none missing.
  add_test(NAME examples/sweep_merge
    COMMAND ${CMAKE_COMMAND} -DOUT=${_sweep}/merged "-DFILES=rows.csv;summary.json"
            -DMATCH_FILE=summary.json "-DMATCH=\"missing_indices\": \\[\\].*\"scenarios\": 2"
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sweep> --merge ${_sweep}/shard_1 ${_sweep}/shard_2 --out ${_sweep}/merged)
  add_test(NAME examples/sweep_merge_twice
    COMMAND ${CMAKE_COMMAND} -DEXIT=2 "-DMATCH=scenario 0 appears twice"
            -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
            $<TARGET_FILE:excaplan_sweep> --merge ${_sweep}/shard_1 ${_sweep}/shard_1 --out ${_sweep}/merged_twice)
  set_tests_properties(examples/sweep_merge examples/sweep_merge_twice PROPERTIES FIXTURES_REQUIRED sweep_shards)
  set_tests_properties(examples/sweep_small examples/sweep_shard_1 examples/sweep_shard_2 examples/sweep_merge
    examples/sweep_merge_twice PROPERTIES LABELS examples)

  function(excaplan_sweep_bad_argument name match)
    add_test(NAME examples/sweep_bad_${name}
      COMMAND ${CMAKE_COMMAND} -DEXIT=2 "-DMATCH=${match}" -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
              $<TARGET_FILE:excaplan_sweep> ${ARGN})
    set_tests_properties(examples/sweep_bad_${name} PROPERTIES LABELS examples)
  endfunction()
  set(_bad ${PROJECT_BINARY_DIR}/examples_out/sweep_bad)
  excaplan_sweep_bad_argument(count "--count takes a positive integer" --count 0 --out ${_bad})
  excaplan_sweep_bad_argument(no_out "--out DIR is required" --count 3)
  excaplan_sweep_bad_argument(no_count "--count N is required" --out ${_bad})
  excaplan_sweep_bad_argument(jobs "--jobs takes a positive integer" --count 3 --jobs two --out ${_bad})
  excaplan_sweep_bad_argument(seed "--seed takes a non-negative integer" --count 3 --seed -5 --out ${_bad})
  excaplan_sweep_bad_argument(shard "--shard takes K/M with 1 <= K <= M" --count 3 --shard 3/2 --out ${_bad})
  excaplan_sweep_bad_argument(timeout "--timeout takes a number > 0" --count 3 --timeout 0 --out ${_bad})
  excaplan_sweep_bad_argument(backend "unknown NLP back end 'snopt'" --count 3 --backend snopt --out ${_bad})
  excaplan_sweep_bad_argument(unknown "unknown argument '--frobnicate'" --count 3 --frobnicate --out ${_bad})
  excaplan_sweep_bad_argument(merge_empty "--merge needs at least one sweep directory" --merge --out ${_bad})
  excaplan_sweep_bad_argument(merge_count "--merge takes only --out, not --count" --merge ${_bad}/a --count 3 --out ${_bad})
  excaplan_sweep_bad_argument(merge_missing "rows.csv' does not exist" --merge ${_bad}/none --out ${_bad}/m)
endif()
