# cmake --install: headers, the library, the qmigrate executable, the bundled examples and a
# CMake package so that a controller can find_package(qmigrate) and link qmigrate::qmigrate.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

get_property(module_targets GLOBAL PROPERTY QMIGRATE_MODULE_TARGETS)
install(TARGETS qmigrate_qmigrate ${module_targets} EXPORT qmigrateTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY lib/include/qmigrate DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
if(TARGET qmigrate)
  install(TARGETS qmigrate RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(DIRECTORY schemas/ DESTINATION ${CMAKE_INSTALL_DATADIR}/qmigrate/schemas)
install(DIRECTORY migrations/ DESTINATION ${CMAKE_INSTALL_DATADIR}/qmigrate/migrations)

install(EXPORT qmigrateTargets NAMESPACE qmigrate:: FILE qmigrateTargets.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qmigrate)
configure_package_config_file(cmake/qmigrateConfig.cmake.in
  "${PROJECT_BINARY_DIR}/qmigrateConfig.cmake"
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qmigrate)
write_basic_package_version_file("${PROJECT_BINARY_DIR}/qmigrateConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${PROJECT_BINARY_DIR}/qmigrateConfig.cmake"
              "${PROJECT_BINARY_DIR}/qmigrateConfigVersion.cmake"
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qmigrate)
