# The qmigrate library: public API in include/qmigrate/, modules in src/<module>/.
# Each module is a library of its own (static, or shared with BUILD_SHARED_LIBS) so that its
# dependencies are explicit and point one way; qmigrate::qmigrate is all of them together.
#   common <- schema <- relation <- transfer ;  schema <- store ;  schema <- io ;  store <- agent
#   transfer, store <- migration ;  agent <- capi ;  relation <- recording
function(qmigrate_module name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "PUBLIC_DEPS;PRIVATE_DEPS")
  file(GLOB sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/${name}/*.cpp")
  if(NOT sources)  # a module whose first source file is not written yet
    set(sources "${CMAKE_CURRENT_BINARY_DIR}/empty_${name}.cpp")
    file(WRITE "${sources}" "")
  endif()
  add_library(qmigrate_${name} ${sources})
  add_library(qmigrate::${name} ALIAS qmigrate_${name})
  set_target_properties(qmigrate_${name} PROPERTIES OUTPUT_NAME qmigrate_${name}
                                                    EXPORT_NAME ${name}
                                                    POSITION_INDEPENDENT_CODE ON
                                                    LINKER_LANGUAGE CXX)
  target_compile_features(qmigrate_${name} PUBLIC cxx_std_20)
  target_include_directories(qmigrate_${name}
    PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
    PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_compile_definitions(qmigrate_${name} PRIVATE QMIGRATE_VERSION="${PROJECT_VERSION}")
  target_link_libraries(qmigrate_${name} PUBLIC ${arg_PUBLIC_DEPS} PRIVATE ${arg_PRIVATE_DEPS})
  qmigrate_set_warnings(qmigrate_${name})
  set_property(GLOBAL APPEND PROPERTY QMIGRATE_MODULE_TARGETS qmigrate_${name})
endfunction()

qmigrate_module(common PRIVATE_DEPS nlohmann_json::nlohmann_json)
# installed_share_dir(): the install layout's path from bin/ to share/qmigrate, so that the
# share directory is found from the executable, wherever the prefix was moved.
include(GNUInstallDirs)
file(RELATIVE_PATH qmigrate_bin_to_share "${CMAKE_INSTALL_FULL_BINDIR}"
     "${CMAKE_INSTALL_FULL_DATADIR}/qmigrate")
target_compile_definitions(qmigrate_common PRIVATE
                           QMIGRATE_BIN_TO_SHARE_DIR="${qmigrate_bin_to_share}")
qmigrate_module(schema PUBLIC_DEPS qmigrate_common PRIVATE_DEPS nlohmann_json::nlohmann_json)
qmigrate_module(relation PUBLIC_DEPS qmigrate_schema
                PRIVATE_DEPS nlohmann_json::nlohmann_json TBB::tbb Boost::headers)
qmigrate_module(transfer PUBLIC_DEPS qmigrate_relation PRIVATE_DEPS TBB::tbb $<BUILD_INTERFACE:Eigen3::Eigen>)
qmigrate_module(store PUBLIC_DEPS qmigrate_schema
                PRIVATE_DEPS SQLite::SQLite3 nlohmann_json::nlohmann_json PkgConfig::xxhash
                             PkgConfig::zstd TBB::tbb)
qmigrate_module(io PUBLIC_DEPS qmigrate_schema)
qmigrate_module(recording PUBLIC_DEPS qmigrate_relation PRIVATE_DEPS nlohmann_json::nlohmann_json)
qmigrate_module(agent PUBLIC_DEPS qmigrate_store Eigen3::Eigen
                PRIVATE_DEPS Boost::serialization nlohmann_json::nlohmann_json PkgConfig::xxhash
                             PkgConfig::zstd)
qmigrate_module(migration PUBLIC_DEPS qmigrate_transfer qmigrate_store qmigrate_recording
                PRIVATE_DEPS nlohmann_json::nlohmann_json)
qmigrate_module(capi PUBLIC_DEPS qmigrate_agent)  # qmigrate/c_api.h

add_library(qmigrate_qmigrate INTERFACE)
add_library(qmigrate::qmigrate ALIAS qmigrate_qmigrate)
set_target_properties(qmigrate_qmigrate PROPERTIES EXPORT_NAME qmigrate)
target_link_libraries(qmigrate_qmigrate INTERFACE qmigrate_common qmigrate_schema qmigrate_relation
  qmigrate_transfer qmigrate_store qmigrate_io qmigrate_agent qmigrate_capi qmigrate_recording
  qmigrate_migration)

# Simulators of the paper's case studies: a library of their own, not part of the embedding API.
file(GLOB sim_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/sim/src/*.cpp")
if(sim_sources)
  add_library(qmigrate_sim STATIC ${sim_sources})
  add_library(qmigrate::sim ALIAS qmigrate_sim)
  target_compile_features(qmigrate_sim PUBLIC cxx_std_20)
  target_include_directories(qmigrate_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sim/include
                                          PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/sim/src)
  # Only the error type of the library; Eigen for value iteration, private.
  target_link_libraries(qmigrate_sim PUBLIC qmigrate_common PRIVATE Eigen3::Eigen)
  qmigrate_set_warnings(qmigrate_sim)
endif()
