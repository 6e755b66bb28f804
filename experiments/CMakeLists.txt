# Everything but main.cpp forms a library so that tests can drive the commands.
# commands/ (the CLI) -> fitting/ (config, pipeline, provenance) ->
# analysis/ (certificate, evaluation, metrics) -> sweeps/ (studies) ->
# output/ (atomic files, figures through Python).
set(DIFFEOFLOW_EXPERIMENTS_PARTS commands fitting analysis sweeps output)
set(DIFFEOFLOW_EXPERIMENTS_SOURCES)
foreach(part ${DIFFEOFLOW_EXPERIMENTS_PARTS})
  file(GLOB part_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/*.cpp)
  list(APPEND DIFFEOFLOW_EXPERIMENTS_SOURCES ${part_sources})
endforeach()
list(REMOVE_ITEM DIFFEOFLOW_EXPERIMENTS_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/commands/main.cpp)
add_library(diffeoflow_experiments STATIC ${DIFFEOFLOW_EXPERIMENTS_SOURCES})
add_library(diffeoflow::experiments ALIAS diffeoflow_experiments)
target_link_libraries(diffeoflow_experiments
  PUBLIC diffeoflow::ridge CLI11::CLI11 nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)
# The interpreter that draws the figures (python_plot.hpp says why it is
# fixed here and not taken from PATH), and the build tree's package folder.
if(EXISTS /usr/bin/python3)
  set(DIFFEOFLOW_DEFAULT_PYTHON /usr/bin/python3)
else()
  set(DIFFEOFLOW_DEFAULT_PYTHON python3)
endif()
set(DIFFEOFLOW_PYTHON "${DIFFEOFLOW_DEFAULT_PYTHON}" CACHE STRING
    "Python interpreter with matplotlib that draws the figures (overridden at run time by $DIFFEOFLOW_PYTHON)")
set_source_files_properties(output/python_plot.cpp PROPERTIES
  SKIP_PRECOMPILE_HEADERS ON
  COMPILE_DEFINITIONS "DIFFEOFLOW_PYTHON_EXECUTABLE=\"${DIFFEOFLOW_PYTHON}\";DIFFEOFLOW_PYTHON_BUILD_DIR=\"${CMAKE_BINARY_DIR}/python\"")
diffeoflow_library_settings(diffeoflow_experiments)

add_executable(diffeoflow commands/main.cpp)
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
