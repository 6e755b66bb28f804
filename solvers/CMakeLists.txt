# Two libraries. The generic solvers (LM, Adam, the one-step linear least
# squares, the Solve() dispatch and the summary they return) see a fit only
# through the FitProblem interface. The ridge closed form is written for
# linear fields (LatentEulerProblem's feature matrices), so it sits above the
# problems.
add_library(diffeoflow_solvers STATIC
  adam_solver.cpp
  levenberg_marquardt_solver.cpp
  linear_least_squares_solver.cpp
  solver.cpp
  solver_summary.cpp)
add_library(diffeoflow::solvers ALIAS diffeoflow_solvers)
target_link_libraries(diffeoflow_solvers
  PUBLIC diffeoflow::fit_problem Ceres::ceres nlohmann_json::nlohmann_json
  PRIVATE BLAS::BLAS LAPACK::LAPACK ${CMAKE_DL_LIBS})
diffeoflow_library_settings(diffeoflow_solvers)

add_library(diffeoflow_ridge STATIC ridge_solver.cpp latent_euler_problem.cpp)
add_library(diffeoflow::ridge ALIAS diffeoflow_ridge)
target_link_libraries(diffeoflow_ridge PUBLIC diffeoflow::solvers diffeoflow::problems)
diffeoflow_library_settings(diffeoflow_ridge diffeoflow_solvers)
