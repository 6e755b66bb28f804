# The Python package: python/diffeoflow (pure Python) around the _core
# extension module, assembled in <build>/python/diffeoflow.
#
# Built for the system interpreter by default: Debian's python3-numpy,
# python3-pytest and python3-matplotlib belong to /usr/bin/python3, and
# another python3 earlier in PATH (pyenv, a virtualenv) would not see them.
# The CLI's figures run the same interpreter (DIFFEOFLOW_PYTHON).
if(NOT DEFINED Python_EXECUTABLE AND EXISTS "${DIFFEOFLOW_PYTHON}")
  set(Python_EXECUTABLE "${DIFFEOFLOW_PYTHON}")
endif()
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.6 REQUIRED CONFIG)

set(DIFFEOFLOW_PYTHON_PACKAGE_DIR ${CMAKE_BINARY_DIR}/python/diffeoflow)
# NO_EXTRAS: no link-time optimisation, which gains nothing for one file.
pybind11_add_module(diffeoflow_python NO_EXTRAS core_module.cpp)
target_link_libraries(diffeoflow_python PRIVATE diffeoflow::experiments)
set_target_properties(diffeoflow_python PROPERTIES
  OUTPUT_NAME _core
  LIBRARY_OUTPUT_DIRECTORY ${DIFFEOFLOW_PYTHON_PACKAGE_DIR})
add_dependencies(diffeoflow_python diffeoflow_version)
# `eval --plot` and `figures` run this package from the build tree.
add_dependencies(diffeoflow diffeoflow_python)

file(GLOB DIFFEOFLOW_PYTHON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/diffeoflow/*.py)
foreach(source ${DIFFEOFLOW_PYTHON_SOURCES})
  get_filename_component(name ${source} NAME)
  configure_file(${source} ${DIFFEOFLOW_PYTHON_PACKAGE_DIR}/${name} COPYONLY)
endforeach()

execute_process(
  COMMAND ${Python_EXECUTABLE} -c "import sysconfig; print(sysconfig.get_path('platlib'))"
  OUTPUT_VARIABLE DIFFEOFLOW_PYTHON_DEFAULT_INSTALL_DIR OUTPUT_STRIP_TRAILING_WHITESPACE)
set(DIFFEOFLOW_PYTHON_INSTALL_DIR "${DIFFEOFLOW_PYTHON_DEFAULT_INSTALL_DIR}" CACHE PATH
    "Where `cmake --install` puts the diffeoflow package (the interpreter's site folder)")
install(TARGETS diffeoflow_python LIBRARY DESTINATION ${DIFFEOFLOW_PYTHON_INSTALL_DIR}/diffeoflow)
install(FILES ${DIFFEOFLOW_PYTHON_SOURCES} DESTINATION ${DIFFEOFLOW_PYTHON_INSTALL_DIR}/diffeoflow)

if(DIFFEOFLOW_BUILD_TESTS)
  add_test(NAME python_package
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  set_tests_properties(python_package PROPERTIES
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;DIFFEOFLOW_DATA=${DIFFEOFLOW_TEST_DATA};DIFFEOFLOW_CLI=$<TARGET_FILE:diffeoflow>;PYTHONDONTWRITEBYTECODE=1"
    TIMEOUT 600)
endif()
