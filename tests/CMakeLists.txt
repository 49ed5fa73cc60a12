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
  if(dir STREQUAL "sim" AND TARGET qmigrate_sim)
    target_link_libraries(${target} PRIVATE qmigrate_sim)
  endif()
  target_link_libraries(${target} PRIVATE GTest::gtest_main GTest::gmock rapidcheck
                                          nlohmann_json::nlohmann_json)
  target_compile_definitions(${target} PRIVATE QMIGRATE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(dir STREQUAL "qlab" AND TARGET qlab)
    add_dependencies(${target} qlab qmigrate)  # lineage_test inspects qlab's tables
  endif()
  if(dir STREQUAL "cli")
    target_compile_definitions(${target} PRIVATE QMIGRATE_BINARY="$<TARGET_FILE:qmigrate>")
    add_dependencies(${target} qmigrate)
  endif()
  gtest_discover_tests(${target} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endforeach()

# The consumer project (tests/consumer) builds against the installed package and runs a short
# control loop: proves that find_package(qmigrate) works for a controller.
set(consumer_prefix "${CMAKE_BINARY_DIR}/consumer-prefix")
add_test(NAME consumer.install
         COMMAND ${CMAKE_COMMAND} --install ${CMAKE_BINARY_DIR} --prefix ${consumer_prefix} --config $<CONFIG>)
set_tests_properties(consumer.install PROPERTIES FIXTURES_SETUP qmigrate_installed)
add_test(NAME consumer.build_and_run
         COMMAND ${CMAKE_COMMAND} -DQMIGRATE_PREFIX=${consumer_prefix}
                 -DCONSUMER_BINARY_DIR=${CMAKE_BINARY_DIR}/consumer-build
                 -DCONSUMER_GENERATOR=${CMAKE_GENERATOR} -DCONSUMER_BUILD_TYPE=$<CONFIG>
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/consumer_test.cmake)
set_tests_properties(consumer.build_and_run PROPERTIES FIXTURES_REQUIRED qmigrate_installed TIMEOUT 600)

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
