# The compiled closed-loop kernel, taskspace_fsmc._kernel (see cpp/kernel.cpp).
# Built by scikit-build-core against the Pinocchio C++ library of the `pin` wheel, whose
# headers and CMake config live under site-packages/cmeel.prefix of the build environment.
cmake_minimum_required(VERSION 3.18...3.31)
project(taskspace_fsmc_kernel LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# The robots/ folder ships inside the package (taskspace_fsmc/robots_data), so a wheel install
# loads the paper's arm through importlib.resources; a source checkout reads robots/ itself.
install(DIRECTORY robots/ DESTINATION taskspace_fsmc/robots_data)

# The package works without the kernel (taskspace_fsmc.kernel.available() is then False and
# everything runs in Python): pip install . -Ccmake.define.TASKSPACE_FSMC_KERNEL=OFF
option(TASKSPACE_FSMC_KERNEL "build the compiled closed-loop kernel" ON)
if(NOT TASKSPACE_FSMC_KERNEL)
  message(WARNING "TASKSPACE_FSMC_KERNEL=OFF: installing without the compiled kernel")
  return()
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# Where the cmeel wheels (pin, libpinocchio, cmeel-eigen, cmeel-boost) put their prefix.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import sys, pathlib; print(';'.join(str(p / 'cmeel.prefix') for p in map(pathlib.Path, sys.path) if (p / 'cmeel.prefix' / 'lib' / 'cmake' / 'pinocchio').is_dir()))"
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE cmeel_rc)
if(NOT cmeel_rc EQUAL 0 OR CMEEL_PREFIX STREQUAL "")
  message(FATAL_ERROR "no cmeel.prefix with Pinocchio found on ${Python_EXECUTABLE}'s sys.path "
                      "(the `pin` wheel is a build requirement in pyproject.toml)")
endif()
message(STATUS "Pinocchio from ${CMEEL_PREFIX}")
list(PREPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIX})

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

# The wheel's own CMake config carries its compile definitions (BOOST_MPL_LIMIT_*...) and
# no -march flags: Eigen's vectorisation here must match the library's (plain x86-64), so
# nothing like -march=native is added.
find_package(pinocchio 4.1 CONFIG REQUIRED)

nanobind_add_module(_kernel NB_STATIC cpp/kernel.cpp)
target_link_libraries(_kernel PRIVATE pinocchio::pinocchio_default)
target_compile_options(_kernel PRIVATE -O3)

# At run time the libraries come from the `pin` wheel installed next to this package:
# site-packages/taskspace_fsmc/_kernel.so -> site-packages/cmeel.prefix/lib.
set_target_properties(_kernel PROPERTIES
  INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib;$ORIGIN/../../cmeel.prefix/lib"
  BUILD_WITH_INSTALL_RPATH OFF)
install(TARGETS _kernel LIBRARY DESTINATION taskspace_fsmc)
