# Builds and runs the consumer project against qmigrate (cmake -P script), as a controller
# project would use it. Two ways:
#   package:  cmake -DQMIGRATE_PREFIX=/tmp/qm-prefix -DCONSUMER_BINARY_DIR=/tmp/consumer-build
#                   [-DQMIGRATE_BUILD_DIR=build]   (install that build tree into the prefix first)
#                   [-DMOVE_PREFIX_TO=/tmp/qm-moved] (then move the prefix there and use it)
#                   [-DCONSUMER_GENERATOR=Ninja] [-DCONSUMER_BUILD_TYPE=Release]
#                   [-DCONSUMER_LAUNCHER=ccache]
#                   -P tests/consumer/consumer_test.cmake
#             finds the installed package, and checks that the installed qmigrate finds its
#             bundled relations (share/qmigrate/migrations) from wherever the prefix is;
#   subdirectory: the same with -DQMIGRATE_SOURCE_DIR=<repo> instead of a prefix: the consumer
#             includes qmigrate with add_subdirectory().
# Fails (non-zero exit) when a step fails, or when the package was found anywhere but in the
# prefix.
cmake_minimum_required(VERSION 3.25)

if(NOT DEFINED CONSUMER_BINARY_DIR)
  message(FATAL_ERROR "consumer_test.cmake: pass -DCONSUMER_BINARY_DIR=...")
endif()
if(NOT DEFINED QMIGRATE_PREFIX AND NOT DEFINED QMIGRATE_SOURCE_DIR)
  message(FATAL_ERROR "consumer_test.cmake: pass -DQMIGRATE_PREFIX=... or -DQMIGRATE_SOURCE_DIR=...")
endif()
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
set(launcher_args)
if(DEFINED CONSUMER_LAUNCHER AND NOT CONSUMER_LAUNCHER STREQUAL "")  # e.g. ccache
  set(launcher_args "-DCMAKE_CXX_COMPILER_LAUNCHER=${CONSUMER_LAUNCHER}")
endif()

function(run_step what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE result OUTPUT_VARIABLE out ERROR_VARIABLE err)
  message(STATUS "${what}:\n${out}${err}")
  if(NOT result EQUAL 0)
    message(FATAL_ERROR "consumer test: ${what} failed (${result})")
  endif()
  set(step_output "${out}" PARENT_SCOPE)
endfunction()

if(DEFINED QMIGRATE_PREFIX)
  if(DEFINED QMIGRATE_BUILD_DIR)
    file(REMOVE_RECURSE "${QMIGRATE_PREFIX}")
    run_step("install" "${CMAKE_COMMAND}" --install "${QMIGRATE_BUILD_DIR}" --prefix "${QMIGRATE_PREFIX}")
  endif()
  if(NOT EXISTS "${QMIGRATE_PREFIX}")
    message(FATAL_ERROR "consumer test: no qmigrate installed in ${QMIGRATE_PREFIX}")
  endif()
  if(DEFINED MOVE_PREFIX_TO)  # a relocated installation: nothing may point at the old place
    file(REMOVE_RECURSE "${MOVE_PREFIX_TO}")
    file(RENAME "${QMIGRATE_PREFIX}" "${MOVE_PREFIX_TO}")
    set(QMIGRATE_PREFIX "${MOVE_PREFIX_TO}")
  endif()
  # Only the prefix: no package registry, no build tree, no system-wide qmigrate.
  set(consumer_args "-DCMAKE_PREFIX_PATH=${QMIGRATE_PREFIX}" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF)
else()
  set(consumer_args "-DQMIGRATE_SOURCE_DIR=${QMIGRATE_SOURCE_DIR}")
endif()

file(REMOVE_RECURSE "${CONSUMER_BINARY_DIR}")
run_step("configure" "${CMAKE_COMMAND}" -S "${CONSUMER_SOURCE_DIR}" -B "${CONSUMER_BINARY_DIR}"
         ${generator_args} ${launcher_args} "-DCMAKE_BUILD_TYPE=${CONSUMER_BUILD_TYPE}"
         ${consumer_args})
if(DEFINED QMIGRATE_PREFIX)
  file(STRINGS "${CONSUMER_BINARY_DIR}/CMakeCache.txt" found REGEX "^qmigrate_DIR:")
  file(REAL_PATH "${QMIGRATE_PREFIX}" prefix_real)
  string(REGEX REPLACE "^qmigrate_DIR:[A-Z]+=" "" found "${found}")
  file(REAL_PATH "${found}" found_real)
  string(FIND "${found_real}" "${prefix_real}/" at)
  if(NOT at EQUAL 0)
    message(FATAL_ERROR "consumer test: qmigrate was found in ${found}, not in ${QMIGRATE_PREFIX}")
  endif()
else()
  # add_subdirectory(): qmigrate's own tests and benchmarks stay out of the controller's build.
  if(EXISTS "${CONSUMER_BINARY_DIR}/qmigrate/tests" OR EXISTS "${CONSUMER_BINARY_DIR}/qmigrate/bench")
    message(FATAL_ERROR "consumer test: add_subdirectory(qmigrate) configured its tests or benchmarks")
  endif()
endif()

run_step("build" "${CMAKE_COMMAND}" --build "${CONSUMER_BINARY_DIR}" --target consumer)
if(EXISTS "${CONSUMER_BINARY_DIR}/consumer")
  set(exe "${CONSUMER_BINARY_DIR}/consumer")
else()
  set(exe "${CONSUMER_BINARY_DIR}/${CONSUMER_BUILD_TYPE}/consumer")  # multi-config generators
endif()
run_step("run" "${exe}")
if(NOT step_output MATCHES "qmigrate consumer: ok")
  message(FATAL_ERROR "consumer test: unexpected output: ${step_output}")
endif()

# The installed qmigrate finds its bundled relation by from/to in the share directory next
# to itself: a crossroad@1 table migrated to crossroad@2 without --relation, from a directory
# without ./migrations and without $QMIGRATE_MIGRATIONS.
if(DEFINED QMIGRATE_PREFIX)
  set(tool "${QMIGRATE_PREFIX}/bin/qmigrate")
  set(work "${CONSUMER_BINARY_DIR}/discovery")
  file(MAKE_DIRECTORY "${work}")
  set(csv "dist_v,dist_h,green,cmd,q\n")
  foreach(v RANGE 5)
    foreach(h RANGE 5)
      foreach(green IN ITEMS V H)
        foreach(cmd IN ITEMS GV GH N)
          math(EXPR q "(${v} * 7 + ${h} * 3) % 11 - 5")
          string(APPEND csv "${v},${h},${green},${cmd},${q}\n")
        endforeach()
      endforeach()
    endforeach()
  endforeach()
  file(WRITE "${work}/old.csv" "${csv}")
  set(share "${QMIGRATE_PREFIX}/share/qmigrate")
  set(env ${CMAKE_COMMAND} -E env --unset=QMIGRATE_MIGRATIONS --unset=QMIGRATE_SCHEMAS)
  execute_process(COMMAND ${env} "${tool}" import plant.db --schema "${share}/schemas/crossroad-1.json"
                          --csv old.csv
                  WORKING_DIRECTORY "${work}" RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "consumer test: qmigrate import failed (${rc}): ${err}")
  endif()
  execute_process(COMMAND ${env} "${tool}" plant.db "${share}/schemas/crossroad-2.json" --json
                  WORKING_DIRECTORY "${work}" RESULT_VARIABLE rc OUTPUT_VARIABLE out
                  ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "consumer test: relation discovery from the installed share directory "
                        "failed (${rc}): ${err}")
  endif()
  file(REAL_PATH "${share}/migrations/crossroad-1-to-2.json" bundled)
  string(FIND "${out}" "${bundled}" at)
  if(at LESS 0)
    message(FATAL_ERROR "consumer test: the migration did not use ${bundled}:\n${out}")
  endif()
  message(STATUS "qmigrate ${QMIGRATE_PREFIX} found its bundled relation ${bundled}")
endif()
