file(GLOB DIFFEOFLOW_INTEGRATORS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(diffeoflow_integrators STATIC ${DIFFEOFLOW_INTEGRATORS_SOURCES})
add_library(diffeoflow::integrators ALIAS diffeoflow_integrators)
target_link_libraries(diffeoflow_integrators
  PUBLIC diffeoflow_options Eigen3::Eigen Threads::Threads
  PRIVATE SUNDIALS::cvodes SUNDIALS::nvecserial SUNDIALS::sunmatrixdense SUNDIALS::sunlinsoldense)
diffeoflow_library_settings(diffeoflow_integrators)
