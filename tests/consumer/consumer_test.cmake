# Builds and runs the consumer project against an installed qmigrate (cmake -P script).
#   cmake -DQMIGRATE_PREFIX=/tmp/qm-prefix -DCONSUMER_BINARY_DIR=/tmp/consumer-build
#         [-DQMIGRATE_BUILD_DIR=build]   (install that build tree into the prefix first)
#         [-DCONSUMER_GENERATOR=Ninja] [-DCONSUMER_BUILD_TYPE=Release]
#         -P tests/consumer/consumer_test.cmake
# Fails (non-zero exit) when configuring, building or running the consumer fails, or when the
# package was found anywhere but in QMIGRATE_PREFIX.
cmake_minimum_required(VERSION 3.25)

foreach(var QMIGRATE_PREFIX CONSUMER_BINARY_DIR)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "consumer_test.cmake: pass -D${var}=...")
  endif()
endforeach()
if(NOT DEFINED CONSUMER_SOURCE_DIR)
  set(CONSUMER_SOURCE_DIR "${CMAKE_CURRENT_LIST_DIR}")
endif()
if(NOT DEFINED CONSUMER_BUILD_TYPE)
  set(CONSUMER_BUILD_TYPE Release)
endif()
set(generator_args)
if(DEFINED CONSUMER_GENERATOR AND NOT CONSUMER_GENERATOR STREQUAL "")
  set(generator_args -G "${CONSUMER_GENERATOR}")
endif()

function(run_step what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE result OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "${what}:\n${out}${err}")
  if(NOT result EQUAL 0)
    message(FATAL_ERROR "consumer test: ${what} failed (${result})")
  endif()
  set(step_output "${out}" PARENT_SCOPE)
endfunction()

if(DEFINED QMIGRATE_BUILD_DIR)
  file(REMOVE_RECURSE "${QMIGRATE_PREFIX}")
  run_step("install" "${CMAKE_COMMAND}" --install "${QMIGRATE_BUILD_DIR}" --prefix "${QMIGRATE_PREFIX}")
endif()
if(NOT EXISTS "${QMIGRATE_PREFIX}")
  message(FATAL_ERROR "consumer test: no qmigrate installed in ${QMIGRATE_PREFIX}")
endif()

file(REMOVE_RECURSE "${CONSUMER_BINARY_DIR}")
# Only the prefix: no package registry, no build tree, no system-wide qmigrate.
run_step("configure" "${CMAKE_COMMAND}" -S "${CONSUMER_SOURCE_DIR}" -B "${CONSUMER_BINARY_DIR}"
         ${generator_args} "-DCMAKE_BUILD_TYPE=${CONSUMER_BUILD_TYPE}"
         "-DCMAKE_PREFIX_PATH=${QMIGRATE_PREFIX}" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF)
file(STRINGS "${CONSUMER_BINARY_DIR}/CMakeCache.txt" found REGEX "^qmigrate_DIR:")
file(REAL_PATH "${QMIGRATE_PREFIX}" prefix_real)
string(REGEX REPLACE "^qmigrate_DIR:[A-Z]+=" "" found "${found}")
file(REAL_PATH "${found}" found_real)
string(FIND "${found_real}" "${prefix_real}/" at)
if(NOT at EQUAL 0)
  message(FATAL_ERROR "consumer test: qmigrate was found in ${found}, not in ${QMIGRATE_PREFIX}")
endif()

run_step("build" "${CMAKE_COMMAND}" --build "${CONSUMER_BINARY_DIR}")
if(EXISTS "${CONSUMER_BINARY_DIR}/consumer")
  set(exe "${CONSUMER_BINARY_DIR}/consumer")
else()
  set(exe "${CONSUMER_BINARY_DIR}/${CONSUMER_BUILD_TYPE}/consumer")  # multi-config generators
endif()
run_step("run" "${exe}")
if(NOT step_output MATCHES "qmigrate consumer: ok")
  message(FATAL_ERROR "consumer test: unexpected output: ${step_output}")
endif()
