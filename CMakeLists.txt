cmake_minimum_required(VERSION 3.25)
project(qmigrate VERSION 0.2.0 DESCRIPTION "Context transfer of Q-tables" LANGUAGES CXX)

include(cmake/ProjectOptions.cmake)

# The library's modules as shared libraries (an installed qmigrate then finds them through
# its RUNPATH, relative to itself, so a moved prefix keeps working).
option(BUILD_SHARED_LIBS "Build the qmigrate modules as shared libraries" OFF)
if(BUILD_SHARED_LIBS)
  include(GNUInstallDirs)
  file(RELATIVE_PATH qmigrate_bin_to_lib "${CMAKE_INSTALL_FULL_BINDIR}" "${CMAKE_INSTALL_FULL_LIBDIR}")
  list(APPEND CMAKE_INSTALL_RPATH "$ORIGIN/${qmigrate_bin_to_lib}" "$ORIGIN")
endif()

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

# Tests and benchmarks only for qmigrate's own build, not when a controller project includes
# it with add_subdirectory().
if(PROJECT_IS_TOP_LEVEL)
  # Google Benchmark is optional: the benchmarks are built when it is found (or forced with
  # -DQMIGRATE_BUILD_BENCH=ON, which then requires it). Before tests: the kill loop needs it.
  find_package(benchmark QUIET)
  option(QMIGRATE_BUILD_BENCH "Build the benchmarks in bench/ (needs Google Benchmark)"
         ${benchmark_FOUND})
  include(CTest)
  if(BUILD_TESTING)
    add_subdirectory(tests)
  endif()
  if(QMIGRATE_BUILD_BENCH)
    add_subdirectory(bench)
  endif()
endif()

if(QMIGRATE_FUZZ)
  add_subdirectory(fuzz)
endif()

include(cmake/Install.cmake)
