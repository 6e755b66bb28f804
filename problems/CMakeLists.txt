# data/ -> fields/ -> losses/ -> model/: the demonstrations, the vector
# fields V, the fit problems over them, and the fitted model.
file(GLOB DIFFEOFLOW_PROBLEMS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/*.cpp)
add_library(diffeoflow_problems STATIC ${DIFFEOFLOW_PROBLEMS_SOURCES})
add_library(diffeoflow::problems ALIAS diffeoflow_problems)
target_link_libraries(diffeoflow_problems
  PUBLIC diffeoflow::integrators nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::MATIO ZLIB::ZLIB)
diffeoflow_library_settings(diffeoflow_problems)
