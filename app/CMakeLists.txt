# Executables. They use only the public API of qmigrate::qmigrate (and qmigrate::sim for qlab).
file(GLOB qmigrate_app_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/qmigrate/*.cpp")
if(qmigrate_app_sources)
  add_executable(qmigrate ${qmigrate_app_sources})
  target_link_libraries(qmigrate PRIVATE qmigrate::qmigrate CLI11::CLI11 nlohmann_json::nlohmann_json)
  target_compile_definitions(qmigrate PRIVATE QMIGRATE_VERSION="${PROJECT_VERSION}")
  qmigrate_set_warnings(qmigrate)
endif()

file(GLOB qlab_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/qlab/*.cpp")
if(qlab_sources AND TARGET qmigrate_sim)
  add_executable(qlab ${qlab_sources})
  target_link_libraries(qlab PRIVATE qmigrate::qmigrate qmigrate::sim CLI11::CLI11
                                     nlohmann_json::nlohmann_json TBB::tbb Eigen3::Eigen)
  target_compile_definitions(qlab PRIVATE QMIGRATE_VERSION="${PROJECT_VERSION}")
  qmigrate_set_warnings(qlab)
endif()
