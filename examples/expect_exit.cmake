# ctest helper: runs a program and requires a given exit status and a regular expression in its
# output, standard output and standard error together (ctest's PASS_REGULAR_EXPRESSION alone
# ignores the exit status; WILL_FAIL accepts any failure, a crash included).
#
#   cmake -DEXIT=2 -DMATCH=REGEX -P expect_exit.cmake -- PROGRAM ARGS...
#
# A run that is killed by a signal has a non-numeric status ("Segmentation fault"), which never
# equals EXIT.
if(NOT DEFINED EXIT OR NOT DEFINED MATCH)
  message(FATAL_ERROR "expect_exit.cmake: EXIT and MATCH are required")
endif()
set(_command)
set(_after_separator FALSE)
math(EXPR _last "${CMAKE_ARGC} - 1")
foreach(i RANGE ${_last})
  if(_after_separator)
    list(APPEND _command "${CMAKE_ARGV${i}}")
  elseif("${CMAKE_ARGV${i}}" STREQUAL "--")
    set(_after_separator TRUE)
  endif()
endforeach()
if(NOT _command)
  message(FATAL_ERROR "expect_exit.cmake: no program after --")
endif()
execute_process(COMMAND ${_command} RESULT_VARIABLE _rc ERROR_VARIABLE _err OUTPUT_VARIABLE _out)
set(_all "${_out}${_err}")
if(NOT "${_rc}" STREQUAL "${EXIT}")
  message(FATAL_ERROR "expect_exit.cmake: '${_command}' exited with ${_rc}, expected ${EXIT}; output: ${_all}")
endif()
if(NOT _all MATCHES "${MATCH}")
  message(FATAL_ERROR "expect_exit.cmake: the output of '${_command}' does not match '${MATCH}': ${_all}")
endif()
