# One GoogleTest executable per folder (tests/<module>/*_test.cpp), mirroring lib/src.
# A folder named like a library module links only that module (and what it depends on);
# the others link the whole library. tests/cli runs the real qmigrate binary.
find_package(GTest REQUIRED)
find_package(rapidcheck REQUIRED)
include(GoogleTest)

file(GLOB test_dirs LIST_DIRECTORIES true RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(dir IN LISTS test_dirs)
  if(NOT IS_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/${dir}" OR dir STREQUAL "consumer" OR dir STREQUAL "common")
    continue()
  endif()
  file(GLOB test_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp")
  if(NOT test_sources OR (dir STREQUAL "cli" AND NOT TARGET qmigrate))
    continue()
  endif()
  set(target "${dir}_tests")
  add_executable(${target} ${test_sources})
  target_include_directories(${target} PRIVATE "${PROJECT_SOURCE_DIR}/lib/src" "${CMAKE_CURRENT_SOURCE_DIR}")
  if(TARGET qmigrate_${dir})
    target_link_libraries(${target} PRIVATE qmigrate_${dir})
  else()
    target_link_libraries(${target} PRIVATE qmigrate::qmigrate)
  endif()
  if(dir STREQUAL "sim" AND TARGET qmigrate_sim)  # the simulators and the schemas they check
    target_link_libraries(${target} PRIVATE qmigrate_sim qmigrate::qmigrate)
  endif()
  target_link_libraries(${target} PRIVATE GTest::gtest_main GTest::gmock rapidcheck
                                          nlohmann_json::nlohmann_json)
  target_compile_definitions(${target} PRIVATE QMIGRATE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(dir STREQUAL "qlab" AND TARGET qlab)
    add_dependencies(${target} qlab qmigrate)  # lineage_test inspects qlab's tables
    target_link_libraries(${target} PRIVATE Eigen3::Eigen TBB::tbb)
  endif()
  if(dir STREQUAL "cli")
    target_compile_definitions(${target} PRIVATE QMIGRATE_BINARY="$<TARGET_FILE:qmigrate>")
    add_dependencies(${target} qmigrate)
  endif()
  qmigrate_set_warnings(${target})  # the same warnings as the library
  gtest_discover_tests(${target} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endforeach()

# The consumer project (tests/consumer) builds against qmigrate and runs a short control loop:
# proves that a controller can use it (consumer_test.cmake). consumer.package installs this
# build, moves the prefix and uses it from there (find_package, and the installed qmigrate's
# relation discovery); consumer.shared does the same with BUILD_SHARED_LIBS=ON;
# consumer.subdirectory includes the source tree with add_subdirectory().
set(consumer_common -DCONSUMER_GENERATOR=${CMAKE_GENERATOR} -DCONSUMER_BUILD_TYPE=$<CONFIG>
                    -DCONSUMER_LAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER})
add_test(NAME consumer.package
         COMMAND ${CMAKE_COMMAND} -DQMIGRATE_BUILD_DIR=${CMAKE_BINARY_DIR}
                 -DQMIGRATE_PREFIX=${CMAKE_BINARY_DIR}/consumer-prefix
                 -DMOVE_PREFIX_TO=${CMAKE_BINARY_DIR}/consumer-prefix-moved
                 -DCONSUMER_BINARY_DIR=${CMAKE_BINARY_DIR}/consumer-build ${consumer_common}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/consumer_test.cmake)
set(shared_build "${CMAKE_BINARY_DIR}/consumer-shared-qmigrate")
add_test(NAME consumer.shared_build
         COMMAND ${CMAKE_COMMAND} -E env CMAKE_BUILD_PARALLEL_LEVEL=2
                 ${CMAKE_COMMAND} -S ${PROJECT_SOURCE_DIR} -B ${shared_build} -G ${CMAKE_GENERATOR}
                 -DCMAKE_BUILD_TYPE=$<CONFIG> -DBUILD_SHARED_LIBS=ON -DBUILD_TESTING=OFF
                 -DQMIGRATE_BUILD_BENCH=OFF -DCMAKE_CXX_COMPILER_LAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER})
add_test(NAME consumer.shared_compile
         COMMAND ${CMAKE_COMMAND} --build ${shared_build} --target qmigrate --parallel 2)
add_test(NAME consumer.shared
         COMMAND ${CMAKE_COMMAND} -DQMIGRATE_BUILD_DIR=${shared_build}
                 -DQMIGRATE_PREFIX=${CMAKE_BINARY_DIR}/consumer-shared-prefix
                 -DMOVE_PREFIX_TO=${CMAKE_BINARY_DIR}/consumer-shared-prefix-moved
                 -DCONSUMER_BINARY_DIR=${CMAKE_BINARY_DIR}/consumer-shared-build ${consumer_common}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/consumer_test.cmake)
set_tests_properties(consumer.shared_build PROPERTIES FIXTURES_SETUP qmigrate_shared_configured)
set_tests_properties(consumer.shared_compile PROPERTIES FIXTURES_REQUIRED qmigrate_shared_configured
                                                        FIXTURES_SETUP qmigrate_shared_built)
set_tests_properties(consumer.shared PROPERTIES FIXTURES_REQUIRED qmigrate_shared_built)
add_test(NAME consumer.subdirectory
         COMMAND ${CMAKE_COMMAND} -DQMIGRATE_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                 -DCONSUMER_BINARY_DIR=${CMAKE_BINARY_DIR}/consumer-subdirectory-build
                 ${consumer_common} -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/consumer_test.cmake)
set_tests_properties(consumer.package consumer.shared_build consumer.shared_compile
                     consumer.shared consumer.subdirectory
                     PROPERTIES TIMEOUT 1800 RESOURCE_LOCK qmigrate_consumer_builds)

# Every repository path that README.md, docs/ and the --help texts name exists.
set(paths_binaries)
foreach(tool IN ITEMS qmigrate qlab)
  if(TARGET ${tool})
    string(TOUPPER ${tool} var)
    list(APPEND paths_binaries -D${var}=$<TARGET_FILE:${tool}>)
  endif()
endforeach()
add_test(NAME docs.paths_exist
         COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} ${paths_binaries}
                 -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/paths/paths_test.cmake)

# The README's example controller (the block after "<!-- controller example -->"), compiled with
# the rest so that the README cannot drift from the API.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/README.md")
file(READ "${PROJECT_SOURCE_DIR}/README.md" readme_text)
string(REGEX MATCH "<!-- controller example -->\n```cpp\n(.*)" readme_example "${readme_text}")
string(FIND "${CMAKE_MATCH_1}" "```" readme_example_end)
if(readme_example_end LESS 1)
  message(FATAL_ERROR "README.md: no C++ block after <!-- controller example -->")
endif()
string(SUBSTRING "${CMAKE_MATCH_1}" 0 ${readme_example_end} readme_example)
file(CONFIGURE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/readme_controller.cpp" CONTENT "${readme_example}" @ONLY)
add_executable(readme_controller "${CMAKE_CURRENT_BINARY_DIR}/readme_controller.cpp")
target_link_libraries(readme_controller PRIVATE qmigrate::agent)
qmigrate_set_warnings(readme_controller)

# The control loop that the agent tests kill -9 in the middle of a background save, and the
# qmigrate binary that then verifies the store.
add_executable(background_save_driver agent/driver/background_save_driver.cpp)
target_link_libraries(background_save_driver PRIVATE qmigrate::agent)
target_compile_definitions(agent_tests PRIVATE
  AGENT_SAVE_DRIVER="$<TARGET_FILE:background_save_driver>" QMIGRATE_BINARY="$<TARGET_FILE:qmigrate>")
add_dependencies(agent_tests background_save_driver qmigrate)
target_link_libraries(agent_tests PRIVATE SQLite::SQLite3)  # damages chunks on purpose
target_link_libraries(migration_tests PRIVATE SQLite::SQLite3)  # the same
# The scaling benchmark's numpy script against qmigrate: q, lo and hi of every shape of
# bench/scale_case.py bit for bit at 2^16 pairs (an independent implementation of each relation).
if(TARGET qmigrate)
  add_test(NAME bench.numpy_agrees
           COMMAND bash ${PROJECT_SOURCE_DIR}/bench/scale_check.sh ${CMAKE_BINARY_DIR} all 16)
  set_tests_properties(bench.numpy_agrees PROPERTIES TIMEOUT 600)
endif()
# Crash consistency, short: 10 seeded SIGKILLs of import, migrate and an agent save, each store
# checked with verify (scripts/kill-loop.sh runs 100 and more).
if(TARGET qmigrate AND QMIGRATE_BUILD_BENCH)
  add_test(NAME kill_loop.short COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/kill-loop.sh 10 7)
  set_tests_properties(kill_loop.short PROPERTIES
    ENVIRONMENT "QMIGRATE_BUILD_DIR=${CMAKE_BINARY_DIR}" TIMEOUT 600 RUN_SERIAL TRUE)
endif()
