# data/ -> fields/ -> losses/ -> model/: the demonstrations, the vector
# fields V, the fit problems over them, and the fitted model.
#
# The FitProblem interface is a target of its own: the generic solvers (LM,
# Adam) need nothing else, as a Ceres solver needs only a ceres::Problem.
add_library(diffeoflow_fit_problem STATIC losses/fit_problem.cpp)
add_library(diffeoflow::fit_problem ALIAS diffeoflow_fit_problem)
target_link_libraries(diffeoflow_fit_problem PUBLIC diffeoflow_options Eigen3::Eigen)
diffeoflow_library_settings(diffeoflow_fit_problem NONE)

file(GLOB DIFFEOFLOW_PROBLEMS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/*.cpp)
list(REMOVE_ITEM DIFFEOFLOW_PROBLEMS_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/losses/fit_problem.cpp)
add_library(diffeoflow_problems STATIC ${DIFFEOFLOW_PROBLEMS_SOURCES})
add_library(diffeoflow::problems ALIAS diffeoflow_problems)
target_link_libraries(diffeoflow_problems
  PUBLIC diffeoflow::fit_problem diffeoflow::integrators nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::MATIO ZLIB::ZLIB)
diffeoflow_library_settings(diffeoflow_problems)
