# Everything but main.cpp forms a library so that tests can drive the commands.
file(GLOB DIFFEOFLOW_EXPERIMENTS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM DIFFEOFLOW_EXPERIMENTS_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
add_library(diffeoflow_experiments STATIC ${DIFFEOFLOW_EXPERIMENTS_SOURCES})
add_library(diffeoflow::experiments ALIAS diffeoflow_experiments)
target_link_libraries(diffeoflow_experiments
  PUBLIC diffeoflow::solvers CLI11::CLI11 nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)
# Figures (figures.cpp) draw through cairo to SVG and PNG surfaces.
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
target_link_libraries(diffeoflow_experiments PRIVATE PkgConfig::CAIRO)
diffeoflow_library_settings(diffeoflow_experiments)

add_executable(diffeoflow main.cpp)
target_link_libraries(diffeoflow PRIVATE diffeoflow::experiments)
install(TARGETS diffeoflow RUNTIME DESTINATION bin)
# provenance.cpp and main.cpp include the generated version header.
add_dependencies(diffeoflow_experiments diffeoflow_version)
add_dependencies(diffeoflow diffeoflow_version)

if(DIFFEOFLOW_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED CONFIG)
  file(GLOB DIFFEOFLOW_BENCHMARK_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/benchmarks/*_benchmark.cpp)
  foreach(source ${DIFFEOFLOW_BENCHMARK_SOURCES})
    get_filename_component(name ${source} NAME_WE)
    add_executable(${name} ${source})
    target_link_libraries(${name} PRIVATE diffeoflow::experiments benchmark::benchmark)
  endforeach()
endif()
