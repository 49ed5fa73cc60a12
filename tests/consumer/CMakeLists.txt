# A controller project that uses the installed qmigrate package, nothing of the source tree:
# the proof that `cmake --install` + find_package(qmigrate) is enough to embed the library.
# Built and run by consumer_test.cmake (CTest tests consumer.*), or by hand:
#   cmake -S tests/consumer -B /tmp/consumer -DCMAKE_PREFIX_PATH=/tmp/qm-prefix
#   cmake --build /tmp/consumer && /tmp/consumer/consumer
cmake_minimum_required(VERSION 3.25)
project(qmigrate_consumer LANGUAGES CXX)

if(DEFINED QMIGRATE_SOURCE_DIR)  # a controller that builds qmigrate as part of itself
  add_subdirectory("${QMIGRATE_SOURCE_DIR}" qmigrate)
else()
  find_package(qmigrate 0.2 REQUIRED)
  message(STATUS "qmigrate ${qmigrate_VERSION} from ${qmigrate_DIR}")
endif()

add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE qmigrate::qmigrate)  # brings C++20 and the includes

# The same controller in C through qmigrate/c_api.h; it runs as part of the build, so a failing
# C program fails the consumer test.
enable_language(C)
add_executable(c_consumer c_main.c)
target_link_libraries(c_consumer PRIVATE qmigrate::capi m)
add_custom_command(TARGET c_consumer POST_BUILD COMMAND c_consumer VERBATIM)
