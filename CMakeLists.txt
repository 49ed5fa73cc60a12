cmake_minimum_required(VERSION 3.25)
project(qmigrate VERSION 0.2.0 DESCRIPTION "Context transfer of Q-tables" LANGUAGES CXX)

include(cmake/ProjectOptions.cmake)

find_package(SQLite3 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 2.1 REQUIRED)
find_package(TBB REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS serialization)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(xxhash REQUIRED IMPORTED_TARGET libxxhash)
pkg_check_modules(zstd REQUIRED IMPORTED_TARGET libzstd)

add_subdirectory(lib)
add_subdirectory(app)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()

option(QMIGRATE_BUILD_BENCH "Build the benchmarks in bench/" ON)
if(QMIGRATE_BUILD_BENCH)
  add_subdirectory(bench)
endif()

include(cmake/Install.cmake)
