# libFuzzer targets (QMIGRATE_FUZZ=ON, clang only): every parser of bytes a user may receive
# from elsewhere, built with AddressSanitizer and UBSan. scripts/fuzz.sh builds and runs them.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "QMIGRATE_FUZZ needs clang (configure with CXX=clang++-14)")
endif()

# Each target links only the module it exercises, so that a fuzz build compiles little.
set(fuzz_relation_module qmigrate::relation)
set(fuzz_schema_module qmigrate::schema)
set(fuzz_csv_module qmigrate::io)
set(fuzz_npy_module qmigrate::io)
set(fuzz_store_module qmigrate::store)
set(fuzz_paired_log_module qmigrate::recording)
foreach(name relation schema csv npy store paired_log)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE ${fuzz_${name}_module})
  # The internal headers too (fuzz_relation compares two internal tabulations).
  target_include_directories(fuzz_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
                                                  ${PROJECT_SOURCE_DIR}/lib/src)
  target_compile_definitions(fuzz_${name} PRIVATE QMIGRATE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  qmigrate_set_warnings(fuzz_${name})
endforeach()
