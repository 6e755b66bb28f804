# libFuzzer targets for the readers of untrusted files (scripts/fuzz.sh
# builds and runs them). Only with clang: -fsanitize=fuzzer is clang's.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "DIFFEOFLOW_BUILD_FUZZERS needs clang (configure with the fuzz preset)")
endif()
set(DIFFEOFLOW_FUZZ_TARGETS
  fuzz_mat_file=diffeoflow::problems
  fuzz_model_file=diffeoflow::problems
  fuzz_demonstration_csv=diffeoflow::problems
  fuzz_demonstration_npz=diffeoflow::problems
  fuzz_fit_config=diffeoflow::experiments
  fuzz_study_file=diffeoflow::experiments
  fuzz_point_file=diffeoflow::experiments)
foreach(entry ${DIFFEOFLOW_FUZZ_TARGETS})
  string(REPLACE "=" ";" parts ${entry})
  list(GET parts 0 name)
  list(GET parts 1 library)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${library})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
