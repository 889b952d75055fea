# ctest helper: runs a program and requires a given exit status and a regular expression in its
# standard error (ctest's PASS_REGULAR_EXPRESSION alone ignores the exit status).
#
#   cmake -DEXIT=2 -DMATCH=REGEX -P expect_exit.cmake -- PROGRAM ARGS...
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
execute_process(COMMAND ${_command} RESULT_VARIABLE _rc ERROR_VARIABLE _err OUTPUT_VARIABLE _out)
if(NOT _rc EQUAL EXIT)
  message(FATAL_ERROR "expect_exit.cmake: '${_command}' exited with ${_rc}, expected ${EXIT}; stderr: ${_err}")
endif()
if(NOT _err MATCHES "${MATCH}")
  message(FATAL_ERROR "expect_exit.cmake: the stderr of '${_command}' does not match '${MATCH}': ${_err}")
endif()
