find_package(GTest REQUIRED CONFIG)
include(GoogleTest)

# The code under test is the libraries, built with the build type's flags;
# the test files themselves are assertions and fixtures, whose -O3 code
# generation took most of the build. In Release they are compiled at -O1.
set(DIFFEOFLOW_TEST_COMPILE_OPTIONS $<$<CONFIG:Release>:-O1>)
set(DIFFEOFLOW_TEST_COMPILE_DEFINITIONS
  DIFFEOFLOW_CLI="$<TARGET_FILE:diffeoflow>"
  DIFFEOFLOW_TEST_DATA_DIR="${DIFFEOFLOW_TEST_DATA}")

# One precompiled header for all test files, built with their flags.
if(DIFFEOFLOW_PRECOMPILED_HEADERS)
  add_library(diffeoflow_test_headers OBJECT precompiled_headers.cpp)
  target_link_libraries(diffeoflow_test_headers PRIVATE diffeoflow::integrators
                        nlohmann_json::nlohmann_json GTest::gtest)
  target_compile_options(diffeoflow_test_headers PRIVATE ${DIFFEOFLOW_TEST_COMPILE_OPTIONS})
  target_compile_definitions(diffeoflow_test_headers PRIVATE ${DIFFEOFLOW_TEST_COMPILE_DEFINITIONS})
  target_precompile_headers(diffeoflow_test_headers PRIVATE
                            ${DIFFEOFLOW_PRECOMPILED_HEADER_LIST} <gtest/gtest.h>)
endif()

set(DIFFEOFLOW_TESTS_OF_FIELD_FITS ridge_solver_test solver_test barrier_fit_test)

# One executable per test file: tests/<folder>/<unit>_test.cpp.
file(GLOB_RECURSE DIFFEOFLOW_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(source ${DIFFEOFLOW_TEST_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_compile_options(${name} PRIVATE ${DIFFEOFLOW_TEST_COMPILE_OPTIONS})
  diffeoflow_precompile_headers(${name} diffeoflow_test_headers)
  # Each test links only its own layer, so that work in progress in a higher
  # layer does not break the lower layers' tests.
  get_filename_component(folder ${source} DIRECTORY)
  get_filename_component(layer ${folder} NAME)
  target_link_libraries(${name} PRIVATE diffeoflow::${layer} GTest::gtest_main)
  # The solvers' tests that fit a field (the ridge, a demonstration problem)
  # need the library above the problems; the others link the generic solvers
  # alone, which shows that those need only the FitProblem interface.
  if(name IN_LIST DIFFEOFLOW_TESTS_OF_FIELD_FITS)
    target_link_libraries(${name} PRIVATE diffeoflow::ridge)
  endif()
  target_compile_definitions(${name} PRIVATE ${DIFFEOFLOW_TEST_COMPILE_DEFINITIONS})
  if(layer STREQUAL "experiments")
    add_dependencies(${name} diffeoflow)
  endif()
  # The key list test reads README.md.
  if(name STREQUAL "fit_config_test")
    target_compile_definitions(${name} PRIVATE DIFFEOFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  endif()
  # Tests that write their own (broken) MAT files need matio's write API.
  if(name STREQUAL "lasa_dataset_test" OR name STREQUAL "data_command_test" OR name STREQUAL "eval_command_test")
    target_link_libraries(${name} PRIVATE PkgConfig::MATIO ZLIB::ZLIB)
  endif()
  # The LASA data is never shipped; tests that need it read it from here.
  gtest_discover_tests(${name}
    PROPERTIES ENVIRONMENT "DIFFEOFLOW_DATA=${DIFFEOFLOW_TEST_DATA}"
    DISCOVERY_TIMEOUT 60)
endforeach()
