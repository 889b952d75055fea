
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
  # expect_exit.cmake checks the exit status and a regular expression in the output together.
  # Good input: exit 0, the JSON object with its input echoed and the keys that follow it.
  add_test(NAME examples/inspect
    COMMAND ${CMAKE_COMMAND} -DEXIT=0
            "-DMATCH=\"machine\": \"hx300l_class\".*\"q_theta\": \\[[^0-9-]*1\\.2,[^0-9-]*-0\\.761,[^0-9-]*2\\.096,[^0-9-]*-0\\.134[^0-9].*\"tip\""
            -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
            $<TARGET_FILE:excaplan_inspect> --q-theta 1.2,-0.761,2.096,-0.134 --qdot-theta 0.1,0.2,-0.1,0.3)
  add_test(NAME examples/inspect_machine_file
    COMMAND ${CMAKE_COMMAND} -DEXIT=0
            "-DMATCH=\"M_L\".*\"q_L\": \\[[^0-9-]*0\\.0,[^0-9-]*3\\.0,[^0-9-]*3\\.5,[^0-9-]*2\\.2[^0-9]"
            -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
            $<TARGET_FILE:excaplan_inspect> --machine ${PROJECT_SOURCE_DIR}/data/hx300l_class.json --q-L 0,3.0,3.5,2.2)
  set_tests_properties(examples/inspect examples/inspect_machine_file PROPERTIES LABELS examples)
endif()

if(EXCAPLAN_BUILD_TESTS)
  # The plans run with --deterministic (no wall-clock limit on the NLPs), so that a loaded
  # machine or the sanitizers cannot turn them into max_time; exit 0, the three files, and a
  # solved plan in the summary.
  foreach(case "plan_shallow;shallow;ipopt" "plan_deep_nlopt;deep;nlopt")
    list(GET case 0 _name)
    list(GET case 1 _scenario)
    list(GET case 2 _backend)
    set(_plan_out ${PROJECT_BINARY_DIR}/examples_out/${_name})
    add_test(NAME examples/${_name}
      COMMAND ${CMAKE_COMMAND} -DOUT=${_plan_out} "-DFILES=summary.json;phase2_waypoints.csv;global_trajectory.csv"
              -DMATCH_FILE=summary.json "-DMATCH=\"backend\": \"${_backend}\";\"status\": \"(solved|acceptable)\""
              -DROWS_FILE=global_trajectory.csv -DMIN_ROWS=100
              -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
              $<TARGET_FILE:excaplan_plan> --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/${_scenario}.json
              --backend ${_backend} --deterministic --out ${_plan_out})
    set_tests_properties(examples/${_name} PROPERTIES LABELS examples)
  endforeach()
  # One closed-loop pass, deterministic (the MPC on its iteration budgets): exit 0, the files, a
  # log with rows, and in the summary the status, no unusable MPC plan and plans within the
  # limits to 1e-7 (measured: 0 in every family).
  set(_sim_out ${PROJECT_BINARY_DIR}/examples_out/sim_shallow_one_pass)
  add_test(NAME examples/sim_shallow_one_pass
    COMMAND ${CMAKE_COMMAND} -DOUT=${_sim_out} "-DFILES=summary.json;log.csv;terrain.csv"
            -DMATCH_FILE=summary.json
            "-DMATCH=\"status\": \"(max_passes|target_reached)\";\"mpc_unusable\": 0,;\"passes\": 1,;\"max_violation\": {[^}]*\"flow\": (0\\.0|[0-9.]+e-(0[7-9]|[1-9][0-9])),[^}]*\"force\": (0\\.0|[0-9.]+e-(0[7-9]|[1-9][0-9])),[^}]*\"power\": (0\\.0|[0-9.]+e-(0[7-9]|[1-9][0-9])),[^}]*\"stroke\": (0\\.0|[0-9.]+e-(0[7-9]|[1-9][0-9]))[^0-9]"
            -DROWS_FILE=log.csv -DMIN_ROWS=1000
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json
            --passes 1 --log-every 10 --deterministic --out ${_sim_out})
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
  # A scenario's terrain.max_wall_slope_deg reaches the goal (summary.json says it).
  set(_loose_out ${PROJECT_BINARY_DIR}/examples_out/sim_small_trench_loose)
  add_test(NAME examples/sim_small_trench_loose_walls
    COMMAND ${CMAKE_COMMAND} -DOUT=${_loose_out} "-DFILES=summary.json"
            -DMATCH_FILE=summary.json
            "-DMATCH=\"max_wall_slope_deg\": 3[45]\\.[0-9];\"status\": \"(max_passes|target_reached)\""
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_and_check.cmake --
            $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/tests/data/small_trench_loose.json
            --passes 1 --log-every 50 --deterministic --out ${_loose_out})
  set_tests_properties(examples/sim_small_trench_loose_walls PROPERTIES LABELS examples)
  foreach(bad 0 -1 two)
    add_test(NAME examples/sim_bad_passes_${bad}
      COMMAND ${CMAKE_COMMAND} -DEXIT=2 "-DMATCH=--passes takes a positive integer or auto"
              -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
              $<TARGET_FILE:excaplan_sim> --scenario ${PROJECT_SOURCE_DIR}/tests/data/small_trench.json
              --passes ${bad} --out ${PROJECT_BINARY_DIR}/examples_out/bad)
    set_tests_properties(examples/sim_bad_passes_${bad} PROPERTIES LABELS examples)
  endforeach()

  # Bad input, a table per program: each row requires exit status 2 (the programs' usage and
  # input error) and a message naming the problem. A crash, a bare exception or a silent exit
  # fails the row. Scenario edits are made here from shallow.json (each edit must still apply).
  set(_bad ${PROJECT_BINARY_DIR}/examples_out/bad_input)
  file(MAKE_DIRECTORY ${_bad})
  file(WRITE ${_bad}/malformed.json "{\n  \"name\": \"malformed\",\n  \"terrain\": {\"x_min\": 4.5,\n")
  file(READ ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json _shallow)
  function(excaplan_edited_scenario name from to)
    string(FIND "${_shallow}" "${from}" _at)
    if(_at EQUAL -1)
      message(FATAL_ERROR "examples/CMakeLists.txt: '${from}' is no longer in examples/scenarios/shallow.json")
    endif()
    string(REPLACE "${from}" "${to}" _text "${_shallow}")
    file(WRITE ${_bad}/${name}.json "${_text}")
  endfunction()
  excaplan_edited_scenario(horizon "\"horizon\": 50" "\"horizon\": 100000")
  excaplan_edited_scenario(horizon_text "\"horizon\": 50" "\"horizon\": \"fifty\"")
  excaplan_edited_scenario(dt_plant "\"dt_plant\": 0.001" "\"dt_plant\": 1e-9")
  excaplan_edited_scenario(region "\"x_max\": 9.5" "\"x_max\": 4.51")
  excaplan_edited_scenario(huge_number "\"swing_dig\": 0.0" "\"swing_dig\": 1e308")
  excaplan_edited_scenario(start "[1.2, -0.760963554, 2.096140432, -0.134390352]" "[1.2, -0.76, 3.0, -0.13]")

  function(excaplan_bad_input program name match)
    add_test(NAME examples/${program}_bad_${name}
      COMMAND ${CMAKE_COMMAND} -DEXIT=2 "-DMATCH=${match}" -P ${CMAKE_CURRENT_SOURCE_DIR}/expect_exit.cmake --
              $<TARGET_FILE:excaplan_${program}> ${ARGN})
    set_tests_properties(examples/${program}_bad_${name} PROPERTIES LABELS examples)
  endfunction()
  set(_q --q-L 0,3.0,3.5,2.2)
  excaplan_bad_input(inspect nan "^excaplan_inspect: --q-theta: 'nan' is not a finite number.$" --q-theta 0,nan,1,0)
  excaplan_bad_input(inspect infinite "--q-theta: '1e999' is not a finite number" --q-theta 1e999,0,0,0)
  excaplan_bad_input(inspect out_of_stroke "--q-L is out_of_stroke" --q-L 0,3.0,5.0,2.2)
  excaplan_bad_input(inspect out_of_range "--q-theta is out_of_range" --q-theta 1.2,-0.76,3.0,-0.13)
  excaplan_bad_input(inspect not_a_number "--q-theta: 'x' is not a number" --q-theta 1,2,x,3)
  excaplan_bad_input(inspect count "--q-theta takes exactly 4 comma-separated numbers" --q-theta 1,2,3)
  excaplan_bad_input(inspect trailing_comma "--q-theta takes exactly 4 comma-separated numbers" --q-theta 1,2,3,4,)
  excaplan_bad_input(inspect both "give exactly one of --q-theta and --q-L" --q-theta 1.2,-0.761,2.096,-0.134 ${_q})
  excaplan_bad_input(inspect neither "give exactly one of --q-theta and --q-L" --qdot-theta 0,0,0,0)
  excaplan_bad_input(inspect unknown "unknown argument '--frobnicate'" --frobnicate ${_q})
  excaplan_bad_input(inspect missing_value "--q-L needs a value" --q-L)
  excaplan_bad_input(inspect missing_file "cannot open '${_bad}/none.json'" --machine ${_bad}/none.json ${_q})
  excaplan_bad_input(inspect malformed "'${_bad}/malformed.json' is not valid JSON" --machine ${_bad}/malformed.json ${_q})
  foreach(program plan sim)
    set(_o --out ${_bad}/${program}_out)
    excaplan_bad_input(${program} no_scenario "--scenario FILE is required" ${_o})
    excaplan_bad_input(${program} unknown "unknown argument '--frobnicate'" --frobnicate)
    excaplan_bad_input(${program} missing_value "--scenario needs a value" ${_o} --scenario)
    excaplan_bad_input(${program} missing_file "cannot open '${_bad}/none.json'" --scenario ${_bad}/none.json ${_o})
    excaplan_bad_input(${program} malformed "'${_bad}/malformed.json' is not valid JSON" --scenario ${_bad}/malformed.json ${_o})
    excaplan_bad_input(${program} key "unknown key 'terrain.x_maxx'" --scenario ${PROJECT_SOURCE_DIR}/tests/data/bad_key_scenario.json ${_o})
    excaplan_bad_input(${program} backend "unknown NLP back end 'snopt'" --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json --backend snopt ${_o})
    excaplan_bad_input(${program} horizon "key 'sim.horizon' = 100000 is above its bound 1000" --scenario ${_bad}/horizon.json ${_o})
    excaplan_bad_input(${program} horizon_text "key 'sim.horizon' must be a number" --scenario ${_bad}/horizon_text.json ${_o})
    excaplan_bad_input(${program} dt_plant "key 'sim.dt_plant' = 1e-09 s is outside \\[0.0001, 0.01\\] s" --scenario ${_bad}/dt_plant.json ${_o})
    excaplan_bad_input(${program} region "the dig region \\[4.5, 4.51\\] m is shorter than 0.1 m" --scenario ${_bad}/region.json ${_o})
    excaplan_bad_input(${program} huge_number "key 'swing_dig' = 1e\\+308 is outside the swing limits" --scenario ${_bad}/huge_number.json ${_o})
    excaplan_bad_input(${program} out_of_stroke "key 'start_q_theta' is out_of_range" --scenario ${_bad}/start.json ${_o})
  endforeach()
  excaplan_bad_input(plan join "--join takes 'zero' or 'continuous'" --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json --join sideways)
  set(_shallow_args --scenario ${PROJECT_SOURCE_DIR}/examples/scenarios/shallow.json)
  excaplan_bad_input(sim no_out "--out DIR is required" ${_shallow_args})
  excaplan_bad_input(sim log_every "--log-every takes a positive integer" ${_shallow_args} --log-every 0 --out ${_bad}/sim_out)
  excaplan_bad_input(sim budget_nan "--mpc-budget-ms takes a number >= 0" ${_shallow_args} --mpc-budget-ms nan --out ${_bad}/sim_out)
  excaplan_bad_input(sim budget_text "--mpc-budget-ms takes a number >= 0" ${_shallow_args} --mpc-budget-ms fast --out ${_bad}/sim_out)
  excaplan_bad_input(sim budget_negative "--mpc-budget-ms takes a number >= 0" ${_shallow_args} --mpc-budget-ms -1 --out ${_bad}/sim_out)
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
  excaplan_sweep_bad_argument(layer_force "--layer-force-fraction takes a fraction in .0, 1. .0: off., not 2" --count 3
                              --layer-force-fraction 2 --out ${_bad})
  excaplan_sweep_bad_argument(unknown "unknown argument '--frobnicate'" --count 3 --frobnicate --out ${_bad})
  excaplan_sweep_bad_argument(merge_empty "--merge needs at least one sweep directory" --merge --out ${_bad})
  excaplan_sweep_bad_argument(merge_count "--merge takes only --out, not --count" --merge ${_bad}/a --count 3 --out ${_bad})
  excaplan_sweep_bad_argument(merge_missing "rows.csv' does not exist" --merge ${_bad}/none --out ${_bad}/m)
endif()
